"""The one way a component's physics stops: its state is no longer finite.

At a communication step too long for the closed loop (or with gains far from a
stable design) the loop diverges: the voltages grow from step to step until the
plant's explicit integration overflows. The components then raise
:class:`DivergenceError` instead of handing on inf or nan, and the adapters (the FMU
slaves, the in-process run) turn it into a failed step at a known time.
"""

from __future__ import annotations

import math
from collections.abc import Sequence


class DivergenceError(ArithmeticError):
    """A component's state or output stopped being finite; the message says which."""


def all_finite(values: Sequence[float]) -> bool:
    """Whether every value is finite: one sum decides, unless the sum alone overflowed."""
    return math.isfinite(sum(values)) or all(map(math.isfinite, values))


def first_non_finite(names: Sequence[str], values: Sequence[float]) -> str:
    """``"name = value"`` of the first value that is not finite ("" if all are)."""
    for name, value in zip(names, values):
        if not math.isfinite(value):
            return f"{name} = {value}"
    return ""
