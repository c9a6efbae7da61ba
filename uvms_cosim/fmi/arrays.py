"""The FMI 3.0 view of the declaration table: vectors become array variables.

The table declares scalar variables; a vector is a run of structured names
``q[1]``, ``q[2]``, ``q[3]``. FMI 3.0 has arrays, so its FMUs expose each such run as
one variable ``q`` of dimension 3, and everything else about it (type, causality,
unit, start values, description) is read from its elements: nothing is declared
twice. The elements keep their order, so element k of array ``q`` is the scalar
``q[k]`` and ``q[2]`` names the same value in an FMI 2.0 and an FMI 3.0 FMU.
"""

from __future__ import annotations

import os
import re
from dataclasses import dataclass

from .declarations import Component, Value, Variable, element_description

_ELEMENT = re.compile(r"(?P<base>.+)\[(?P<index>[1-9][0-9]*)\]")

FMI3_TYPES = {"Real": "Float64", "Integer": "Int32", "Boolean": "Boolean"}
"""The FMI 3.0 type of each declared type."""


@dataclass(frozen=True)
class ArrayVariable:
    """One FMI 3.0 variable: a scalar of the table, or a vector of it as an array.

    Attributes
    ----------
    name : FMI 3.0 name ("q", "model.l", "V1").
    type : declared type ("Real", "Integer" or "Boolean"); see :data:`FMI3_TYPES`.
    causality, unit, variability : those of its elements.
    description : the description without the element's suffix.
    elements : indices in ``Component.variables`` of its scalars, in order.
    dimension : the array's size, or None for a scalar variable.
    start : start value (a tuple for an array); None for outputs.
    """

    name: str
    type: str
    causality: str
    unit: str
    variability: str
    description: str
    elements: tuple[int, ...]
    dimension: int | None
    start: Value | tuple[Value, ...] | None

    @property
    def fmi3_type(self) -> str:
        return FMI3_TYPES[self.type]


def _split(name: str) -> tuple[str, int] | None:
    match = _ELEMENT.fullmatch(name)
    return None if match is None else (match["base"], int(match["index"]))


def _array(base: str, members: list[tuple[int, Variable]]) -> ArrayVariable:
    first = members[0][1]
    for k, (_, v) in enumerate(members, start=1):
        if v.name != f"{base}[{k}]":
            raise ValueError(f"{base}: element {v.name} where {base}[{k}] was expected")
        for field in ("type", "causality"):
            if getattr(v, field) != getattr(first, field):
                raise ValueError(f"{base}: {v.name} has {field} {getattr(v, field)!r}, "
                                 f"{first.name} has {getattr(first, field)!r}")
    texts = [v.description for _, v in members]
    suffix = element_description("", 1)
    description = first.description.removesuffix(suffix)
    if texts != [element_description(description, k) for k in range(1, len(texts) + 1)]:
        description = os.path.commonprefix(texts).rstrip(" ,") or first.description
    units = [v.unit for _, v in members]
    unit = first.unit
    if len(set(units)) > 1:
        # An FMI 3.0 array has one unit: a vector of mixed units (a twist, a wrench)
        # gets none, and its description names the unit of each element.
        unit = ""
        description = f"{description} (element units: {', '.join(u or '1' for u in units)})"
    starts = None if first.start is None else tuple(v.start for _, v in members)
    return ArrayVariable(base, first.type, first.causality, unit, first.variability,
                         description, tuple(k for k, _ in members), len(members), starts)


def array_variables(component: Component) -> tuple[ArrayVariable, ...]:
    """The FMI 3.0 variables of ``component``, in table order.

    Raises
    ------
    ValueError
        When the elements of a vector are not consecutive, not numbered 1..n, or
        differ in type or causality, or a vector and a scalar share a name. Elements
        of different units make an array without a unit (see the description).
    """
    out: list[ArrayVariable] = []
    seen: set[str] = set()
    variables = list(enumerate(component.variables))
    k = 0
    while k < len(variables):
        index, v = variables[k]
        split = _split(v.name)
        if split is None:
            name = v.name
            out.append(ArrayVariable(v.name, v.type, v.causality, v.unit, v.variability,
                                     v.description, (index,), None, v.start))
            k += 1
        else:
            name = split[0]
            members = [variables[k]]
            k += 1
            while k < len(variables) and (s := _split(variables[k][1].name)) is not None \
                    and s[0] == name:
                members.append(variables[k])
                k += 1
            out.append(_array(name, members))
        if name in seen:
            raise ValueError(f"{component.name}: variable {name} is declared twice or its "
                             "elements are not consecutive in the table")
        seen.add(name)
    return tuple(out)


TIME = ArrayVariable("time", "Real", "independent", "s", "continuous", "Simulation time",
                     (), None, None)
"""The independent variable FMI 3.0 requires; not in the table (an FMU's time is
its own), so it has no elements."""


def fmi3_variables(component: Component) -> tuple[ArrayVariable, ...]:
    """Every variable of the FMI 3.0 FMU of ``component``: value reference k is the
    k-th. The arrays of :func:`array_variables`, then :data:`TIME`."""
    return (*array_variables(component), TIME)
