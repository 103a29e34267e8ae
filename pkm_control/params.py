"""Parameters declared once: a table of specs, and everything derived from it.

Plain Python, no ROS.  Every layer that takes parameters (the guard, the
follower, the simulated drives, the nodes) lists them as :class:`ParamSpec`
rows: name, kind, unit, range, default, whether it may change at run time,
and a description.  The same row gives the library's validation (a reason
that names the parameter and the bound), the ROS ``ParameterDescriptor``
(:func:`pkm_control.ros.common.descriptor`) and README's tables, in the
way ros2_controllers' ``generate_parameter_library`` YAML does, without the
code generator.

Relations between parameters (``lambda_min < lambda_max``) are not a
single row's business; a layer checks them once, after its rows, in its
config's validation.
"""

from __future__ import annotations

import dataclasses
import enum
import math
from typing import Any, Iterable, Mapping, Optional, Sequence

__all__ = ['Kind', 'ParamSpec', 'ParameterError', 'check_all', 'spec_table', 'markdown_table']


class Kind(enum.Enum):
    """The value types a parameter can have (ROS parameter types)."""

    FLOAT = 'double'
    INT = 'integer'
    BOOL = 'bool'
    STRING = 'string'
    FLOAT_ARRAY = 'double[]'
    INT_ARRAY = 'integer[]'
    STRING_ARRAY = 'string[]'

    @property
    def is_array(self) -> bool:
        """True for the list kinds."""
        return self in (Kind.FLOAT_ARRAY, Kind.INT_ARRAY, Kind.STRING_ARRAY)


class ParameterError(ValueError):
    """A parameter value is out of its bound; ``name`` says which, ``reason`` why."""

    def __init__(self, name: str, reason: str):
        super().__init__(f'parameter {name} {reason}')
        self.name = name
        self.reason = reason


def _number(value, integer: bool):
    """``value`` as float (or int), or None if it is not a number of that kind.

    Integers are accepted for floats: ``-p rate:=5`` and ``rate: 5`` in YAML
    arrive as integers, and refusing them is a trap, not a safeguard.
    """
    if isinstance(value, bool):
        return None
    if integer:
        return value if isinstance(value, int) else None
    if isinstance(value, (int, float)):
        return float(value)
    return None


@dataclasses.dataclass(frozen=True)
class ParamSpec:
    """One parameter, declared once.

    :param name: The parameter's name, as in YAML and ``-p``.
    :param kind: Its :class:`Kind`.
    :param default: The value used when none is given (None: required, or
        derived elsewhere, e.g. from the machine preset).
    :param description: What it is, for people (one sentence, no unit).
    :param unit: SI unit ('' for none).
    :param low: Lower bound of a number or of every element (None: none).
    :param high: Upper bound (None: none).
    :param low_open: True if ``low`` itself is excluded (``> low``).
    :param high_open: True if ``high`` itself is excluded (``< high``).
    :param length: Required element count of an array (None: any, >= 1).
    :param choices: Allowed values of a string (or every element).
    :param runtime: True if it may change while the node runs (an on-set
        callback then checks it); False makes it read-only.
    """

    name: str
    kind: Kind
    default: Any
    description: str
    unit: str = ''
    low: Optional[float] = None
    high: Optional[float] = None
    low_open: bool = False
    high_open: bool = False
    length: Optional[int] = None
    choices: Optional[Sequence[str]] = None
    runtime: bool = True

    def bound_text(self) -> str:
        """The bound in words, e.g. '> 0 m/s' or 'in [0, 1)' or 'one of a, b'."""
        unit = f' {self.unit}' if self.unit else ''
        if self.choices is not None:
            return 'one of ' + ', '.join(str(choice) for choice in self.choices)
        lo, hi = self.low, self.high
        if lo is not None and hi is not None:
            return (f'in {"(" if self.low_open else "["}{lo:g}, {hi:g}'
                    f'{")" if self.high_open else "]"}{unit}')
        if lo is not None:
            return f'{">" if self.low_open else ">="} {lo:g}{unit}'
        if hi is not None:
            return f'{"<" if self.high_open else "<="} {hi:g}{unit}'
        return f'finite{unit}' if self.kind in (Kind.FLOAT, Kind.FLOAT_ARRAY) else ''

    def _element_reason(self, value) -> Optional[str]:
        """Why one scalar (or element) is refused, or None."""
        kind = self.kind
        if kind in (Kind.STRING, Kind.STRING_ARRAY):
            if not isinstance(value, str):
                return 'must be a string'
            if self.choices is not None and value not in self.choices:
                return f'must be {self.bound_text()}'
            return None
        if kind is Kind.BOOL:
            return None if isinstance(value, bool) else 'must be true or false'
        integer = kind in (Kind.INT, Kind.INT_ARRAY)
        number = _number(value, integer)
        if number is None:
            return f'must be {"an integer" if integer else "a number"}'
        if not math.isfinite(number):
            return f'must be finite ({self.bound_text() or "a number"})'
        if self.low is not None and (number < self.low or (self.low_open and number == self.low)):
            return f'must be {self.bound_text()}'
        if self.high is not None and (number > self.high
                                      or (self.high_open and number == self.high)):
            return f'must be {self.bound_text()}'
        if self.choices is not None and number not in self.choices:
            return f'must be {self.bound_text()}'
        return None

    def reason(self, value) -> Optional[str]:
        """Why ``value`` is refused ('must be ..., got ...'), or None if it is fine."""
        if self.kind.is_array:
            # rclpy hands arrays over as lists, array.array or numpy arrays.
            if isinstance(value, (str, bytes)) or not hasattr(value, '__len__'):
                return f'must be a list, got {value!r}'
            values = list(value)
            if self.length is not None and len(values) != self.length:
                return f'must have {self.length} values, got {values!r}'
            if not values:
                return 'must not be empty'
            for element in values:
                why = self._element_reason(element)
                if why is not None:
                    return f'{why} (each value), got {values!r}'
            return None
        why = self._element_reason(value)
        return None if why is None else f'{why}, got {value!r}'

    def check(self, value):
        """The value, converted (ints to floats for float kinds, lists to tuples).

        :raises ParameterError: naming the parameter and the bound.
        """
        why = self.reason(value)
        if why is not None:
            raise ParameterError(self.name, why)
        if self.kind is Kind.FLOAT:
            return float(value)
        if self.kind is Kind.FLOAT_ARRAY:
            return tuple(float(v) for v in value)
        if self.kind in (Kind.INT_ARRAY, Kind.STRING_ARRAY):
            return tuple(value)
        return value


def spec_table(specs: Iterable[ParamSpec]) -> Mapping[str, ParamSpec]:
    """The specs by name (name -> spec), refusing a name declared twice."""
    table = {}
    for spec in specs:
        if spec.name in table:
            raise ValueError(f'parameter {spec.name} is declared twice')
        table[spec.name] = spec
    return table


def check_all(table: Mapping[str, ParamSpec], values: Mapping[str, Any]) -> dict:
    """Every value of ``values`` checked against its spec; returns them converted.

    :raises ParameterError: for the first value out of its bound, or a name
        not in the table.
    """
    checked = {}
    for name, value in values.items():
        spec = table.get(name)
        if spec is None:
            raise ParameterError(name, 'is not a parameter here')
        checked[name] = spec.check(value)
    return checked


def _cell(text) -> str:
    return str(text).replace('|', '\\|')


def _value_text(value) -> str:
    if isinstance(value, (list, tuple)):
        return '[' + ', '.join(_value_text(v) for v in value) + ']'
    if isinstance(value, float):
        return f'{value:g}'
    return repr(value) if isinstance(value, str) else str(value)


def markdown_table(specs: Iterable[ParamSpec], start_values: Optional[Mapping] = None) -> str:
    """A README table of the specs: name, default, unit / range, runtime, description.

    :param start_values: name -> the value the shipped parameter files set,
        shown after the default where it differs ("0.1 (YAML 0.5)").
    """
    start_values = start_values or {}
    rows = ['| parameter | default | unit / range | runtime | description |',
            '|---|---|---|---|---|']
    for spec in specs:
        default = '(machine)' if spec.default is None else _value_text(spec.default)
        start = start_values.get(spec.name)
        if spec.name in start_values and _value_text(start) != _value_text(spec.default):
            default += f' (YAML {_value_text(start)})'
        bound = spec.bound_text() or spec.unit
        rows.append(f'| `{spec.name}` | {_cell(default)} | {_cell(bound)} | '
                    f'{"yes" if spec.runtime else "read-only"} | {_cell(spec.description)} |')
    return '\n'.join(rows)
