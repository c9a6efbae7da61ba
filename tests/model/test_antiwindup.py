"""The saturation-aware NN controller (model/antiwindup.py) against the paper controller,
an independent evaluation of its command correction, and PD under the same limit."""

from __future__ import annotations

import dataclasses
import math

import numpy as np
import pytest

from uvms_cosim.fmi.components import build
from uvms_cosim.model.antiwindup import SaturationAwareNNController
from uvms_cosim.model.arm import ArmModel
from uvms_cosim.model.closed_loop import simulate
from uvms_cosim.model.controllers import NNController
from uvms_cosim.model.parameters import NNParameters

STOP, STEP = 5.0, 1e-3


def run(controller, stop: float = STOP):
    return simulate(build("UvmsArm"), build("JointTrajectory"), controller, 0.0, stop, STEP)


def aware(u_max: float) -> SaturationAwareNNController:
    return SaturationAwareNNController(NNParameters(u_max=u_max, antiwindup=True))


def joint_metrics(result) -> tuple[np.ndarray, float, float]:
    """rms_e per joint, rms_ee and the peak |e| within 1 s of the pulse start."""
    s, t = result.signals, result.time
    e = np.stack([s[f"trajectory.q_d[{k}]"] - s[f"plant.q[{k}]"] for k in (1, 2, 3)], axis=1)
    ee = np.linalg.norm(np.stack(
        [s[f"trajectory.ee_d[{k}]"] - s[f"plant.ee[{k}]"] for k in (1, 2, 3)], axis=1), axis=1)
    window = (t >= 1.5 - 1e-12) & (t < 2.5 - 1e-12)
    return np.sqrt(np.mean(e**2, axis=0)), float(np.sqrt(np.mean(ee**2))), float(
        np.max(np.abs(e[window])))


@pytest.fixture(scope="module")
def runs_400():
    return {"aware": run(aware(400.0)), "clipped": run(build("NNController", {"u_max": 400.0})),
            "pd": run(build("PDController", {"u_max": 400.0}))}


def test_the_default_is_the_paper_controller():
    assert NNParameters().antiwindup is False
    assert type(build("NNController")) is NNController
    assert type(build("NNController", {"antiwindup": True})) is SaturationAwareNNController


def test_antiwindup_must_be_a_boolean():
    with pytest.raises(ValueError, match=r"^nn.antiwindup must be true or false, got 2$"):
        NNParameters(antiwindup=2)


@pytest.mark.parametrize("u_max", [0.0, 1e5])
def test_without_a_biting_limit_it_is_the_paper_controller_bit_for_bit(u_max):
    # 1e5 V is above the paper run's 9.6 kV peaks: the limit never bites.
    paper = run(NNController(NNParameters(u_max=u_max)))
    variant = run(aware(u_max))
    for name, values in paper.signals.items():
        assert np.array_equal(values, variant.signals[name]), name
    for name in ("du", "chi"):
        for k in (1, 2, 3):
            assert not np.any(variant.signals[f"controller.{name}[{k}]"])


def _saturated_states(n_wanted: int = 40):
    """Inputs of a 400 V run at the instants where joint 2's command exceeds the limit."""
    result = run(aware(400.0), 2.0)
    s = result.signals
    du2 = s["controller.du[2]"]
    rows = np.flatnonzero(du2 != 0.0)
    rows = rows[np.linspace(0, len(rows) - 1, n_wanted).astype(int)]
    names = (("plant", "q"), ("plant", "dq"), ("plant", "i"), ("trajectory", "q_d"),
             ("trajectory", "dq_d"), ("trajectory", "ddq_d"))
    return [[[float(s[f"{r}.{v}[{k}]"][row]) for k in (1, 2, 3)] for r, v in names]
            for row in rows]


def test_the_partner_keeps_its_acceleration_when_the_limited_joint_falls_short():
    """Independent property of the correction: with joint s delivering Km_s d_s less
    torque than the paper's I_d asks, the partner's new current makes the 2-3 block's
    inverse dynamics give the partner the same acceleration as the paper's command."""
    params = NNParameters(u_max=400.0, antiwindup=True)
    mot = params.motor
    model = ArmModel(params.arm)
    gain = np.array(mot.R) + params.alpha2 * np.array(mot.L)
    km = np.array(mot.Km)
    checked = 0
    for inputs in _saturated_states():
        paper = NNController(dataclasses.replace(params, u_max=0.0, antiwindup=False))
        variant = SaturationAwareNNController(params)
        v = np.array(paper.output(*inputs))
        variant.output(*inputs)
        i = np.array(inputs[2])
        id_paper = np.array(paper.eta) + i
        id_variant = np.array(variant.eta) + i
        d = (np.clip(v, -400.0, 400.0) - v) / gain
        block = model.mass_matrix(np.array(inputs[0]))[1:, 1:]
        tau = km[1:] * id_paper[1:]
        for s, o in ((0, 1), (1, 0)):
            if d[1 + s] == 0.0:
                continue
            short = tau.copy()
            short[s] += km[1 + s] * d[1 + s]
            short[o] = km[1 + o] * id_variant[1 + o]
            accel_paper = np.linalg.solve(block, tau)
            accel_short = np.linalg.solve(block, short)
            assert accel_short[o] == pytest.approx(accel_paper[o], rel=1e-9, abs=1e-9)
            checked += 1
        # Joint 1 is decoupled (M is block diagonal): its command is never corrected.
        assert id_variant[0] == id_paper[0]
    assert checked >= 30


def test_limits_and_bounds_hold_over_the_400_v_run(runs_400):
    s = runs_400["aware"].signals
    params = NNParameters()
    # sigma-modification bound: |W|_F <= k1 sqrt(hidden) / k2 from W(0) = 0.
    bound = params.k1 * math.sqrt(params.hidden) / params.k2
    for name in ("W1_norm", "W2_norm"):
        assert np.all(np.isfinite(s[f"controller.{name}"]))
        assert s[f"controller.{name}"].max() <= bound
    for k in (1, 2, 3):
        assert np.max(np.abs(s[f"controller.u_e[{k}]"])) == 400.0
        assert np.all(np.isfinite(s[f"controller.chi[{k}]"]))
    assert np.all(np.isfinite(s["controller.V1"]))


def test_chi_decays_at_alpha1_while_the_command_is_inside_the_limit(runs_400):
    # From chi(0) = 0 this also means chi stays 0 until the limit first bites (and the
    # unlimited runs above record chi = 0 throughout).
    s = runs_400["aware"].signals
    du = np.stack([s[f"controller.du[{k}]"] for k in (1, 2, 3)], axis=1)
    chi = np.stack([s[f"controller.chi[{k}]"] for k in (1, 2, 3)], axis=1)
    free = np.flatnonzero(~np.any(du[:-1] != 0.0, axis=1) & np.any(chi[:-1] != 0.0, axis=1))
    assert len(free) > 100
    decay = math.exp(-NNParameters().alpha1 * STEP)
    np.testing.assert_array_equal(chi[free + 1], chi[free] * decay)


def test_it_beats_pd_and_the_clipped_controller_at_400_v(runs_400):
    rms, ree, peak = joint_metrics(runs_400["aware"])
    rms_pd, ree_pd, peak_pd = joint_metrics(runs_400["pd"])
    rms_clip, ree_clip, peak_clip = joint_metrics(runs_400["clipped"])
    assert np.all(rms < rms_pd) and ree < ree_pd and peak < peak_pd
    assert np.all(rms < rms_clip) and ree < ree_clip and peak < peak_clip
    # The clipped paper controller does not beat PD: the comparison is not trivial.
    assert not np.all(rms_clip < rms_pd)


def test_it_beats_pd_at_300_v():
    rms, ree, peak = joint_metrics(run(aware(300.0)))
    rms_pd, ree_pd, peak_pd = joint_metrics(run(build("PDController", {"u_max": 300.0})))
    assert np.all(rms < rms_pd) and ree < ree_pd and peak < peak_pd


def test_a_restored_state_continues_bit_for_bit():
    plant, traj = build("UvmsArm"), build("JointTrajectory")
    ctrl = aware(400.0)
    plant.reset(0.0)
    ctrl.reset()

    def advance(c, p, k0, k1):
        out = []
        for k in range(k0, k1):
            t = k * STEP
            x = p.x
            u = c.output(x[0:3], x[3:6], x[6:9], *traj.evaluate(t))
            out.append((*u, *c.du, *c.chi))
            p.step(t, STEP, u)
            c.step(STEP)
        return out

    advance(ctrl, plant, 0, 1520)          # into the pulse, with joint 2 limited
    assert any(ctrl.du) and any(ctrl.chi)
    saved, plant_saved = ctrl.get_state(), plant.get_state()
    first = advance(ctrl, plant, 1520, 1560)
    ctrl.reset()
    ctrl.set_state(saved)
    plant.set_state(plant_saved)
    assert advance(ctrl, plant, 1520, 1560) == first
    with pytest.raises(ValueError, match=r"state must have \d+ values, got 3$"):
        ctrl.set_state([0.0, 0.0, 0.0])
