"""A node's parameters as one ROS-free table: name, type (its default's), default, description,
range or choices. What ROS users know from generate_parameter_library, in plain Python.

Each node has one :class:`ParamSchema` next to the core it configures (``<package>.parameters``)
and one function there turning resolved values into that core's settings. The node declares
from the table (``interfaces_py.params.declare_schema``: descriptors, ranges, the ConfigError
naming a bad parameter) and builds its core with that function; the offline pipeline resolves a
parameter dict against the same table (:meth:`ParamSchema.resolve`: an unknown name is the error
the node gives, a missing one is the declared default) and calls the same function. So no default
and no parameter -> setting mapping is written twice.

The validation rules (type, finite, range, choices) live here for both paths, so a value the node
refuses is refused offline with the same message.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Any, Callable, Iterable, Iterator, Mapping

from .errors import ConfigError

__all__ = ['Param', 'ParamSchema', 'ALWAYS_KNOWN', 'coerce', 'check_value', 'describe',
           'unknown_parameters_error']

# Parameters every rclpy node has, never in a table.
ALWAYS_KNOWN = ('use_sim_time', 'start_type_description_service')
# Overrides rclpy itself reads (QoS overrides): never "unknown".
IGNORED_PREFIXES = ('qos_overrides.',)


@dataclass(frozen=True)
class Param:
    """One parameter of a node.

    ``default`` fixes the type (float, int, bool, str or a list of one of them); a callable
    ``default`` is derived from the values resolved before it (``default(values)``), e.g. a
    receiver layout from the cell's centre and side. ``check(value, values)`` raises ValueError
    with the problem (the parameter is named around it) for what a range cannot say; it runs
    as soon as the value is known, so errors come in declaration order, and its result is unused
    (the settings builders convert)."""

    name: str
    default: Any
    description: str
    min_value: float | None = None
    max_value: float | None = None
    choices: tuple | None = None
    read_only: bool = True
    check: Callable[[Any, Mapping[str, Any]], None] | None = field(default=None, compare=False)

    def default_for(self, values: Mapping[str, Any]) -> Any:
        return self.default(values) if callable(self.default) else self.default

    def validate(self, where: str, raw: Any, values: Mapping[str, Any]) -> Any:
        """``raw`` converted to the declared type, checked; ConfigError naming ``where``.name."""
        what = f'{where}.{self.name}'
        value = check_value(what, self.default_for(values), raw, self.min_value,
                            self.max_value, self.choices)
        if self.check is not None:
            try:
                self.check(value, values)
            except ValueError as exc:
                raise ConfigError(f'{what}: {exc}') from exc
        return value


class ParamSchema:
    """The ordered parameter table of one node (``node_name``: its default name)."""

    def __init__(self, node_name: str, params: Iterable[Param]) -> None:
        self.node_name = node_name
        self.params: tuple[Param, ...] = tuple(params)
        self._by_name = {p.name: p for p in self.params}
        if len(self._by_name) != len(self.params):
            raise ValueError(f'{node_name}: a parameter is listed twice')

    def __iter__(self) -> Iterator[Param]:
        return iter(self.params)

    def __getitem__(self, name: str) -> Param:
        return self._by_name[name]

    def __contains__(self, name: str) -> bool:
        return name in self._by_name

    @property
    def names(self) -> tuple[str, ...]:
        return tuple(self._by_name)

    def without(self, names: Iterable[str], node_name: str | None = None) -> 'ParamSchema':
        """This table less ``names`` (a node that declares only part of it)."""
        drop = set(names)
        missing = drop - set(self._by_name)
        if missing:
            raise KeyError(f'{self.node_name} has no parameter(s) {sorted(missing)}')
        return ParamSchema(node_name or self.node_name, (p for p in self if p.name not in drop))

    def replace(self, name: str, **changes: Any) -> 'ParamSchema':
        """This table with parameter ``name`` changed (tests: a changed default)."""
        import dataclasses

        return ParamSchema(self.node_name, (dataclasses.replace(p, **changes)
                                            if p.name == name else p for p in self))

    def defaults(self) -> dict[str, Any]:
        """Every parameter at its declared default (derived ones in table order)."""
        return self.resolve({}, self.node_name)

    def resolve(self, given: Mapping[str, Any], node: str) -> dict[str, Any]:
        """The values a node named ``node`` (its fully qualified name) would declare when started
        with ``given`` (parameter files and explicit values): the declared default where
        ``given`` has none, every value validated as the node validates it. ConfigError on a
        name the table does not have, worded as the node's (``params.reject_unknown``)."""
        unknown = sorted(n for n in given if n not in self._by_name and n not in ALWAYS_KNOWN
                         and not n.startswith(IGNORED_PREFIXES))
        if unknown:
            raise unknown_parameters_error(node, unknown, self.names)
        where = f'parameter {node}'
        values: dict[str, Any] = {}
        for p in self:
            raw = given[p.name] if p.name in given else p.default_for(values)
            values[p.name] = p.validate(where, raw, values)
        return values


def unknown_parameters_error(node: str, unknown: Iterable[str],
                             known: Iterable[str]) -> ConfigError:
    """The error of a parameter file or ``-p`` setting a parameter node ``node`` never declares."""
    return ConfigError(f'node {node}: unknown parameter(s) {", ".join(sorted(unknown))} '
                       f'(a typo?). Known parameters: '
                       f'{", ".join(sorted(set(known) - set(ALWAYS_KNOWN)))}')


def describe(description: str, min_value: float | None = None, max_value: float | None = None,
             choices: Iterable[Any] | None = None) -> str:
    """The descriptor text introspection shows: the description, then its range / choices."""
    rng = ''
    if min_value is not None or max_value is not None:
        rng = f' [{min_value if min_value is not None else "-inf"}, ' \
              f'{max_value if max_value is not None else "inf"}]'
    if choices is not None:
        rng += f' one of {list(choices)}'
    return description + rng


def _type_name(v: Any) -> str:
    if isinstance(v, bool):
        return 'bool'
    if isinstance(v, int):
        return 'integer'
    if isinstance(v, float):
        return 'float'
    if isinstance(v, str):
        return 'string'
    if isinstance(v, (list, tuple)):
        return 'list'
    return type(v).__name__


def coerce(where: str, default: Any, value: Any) -> Any:
    """Return ``value`` converted to the type of ``default`` or raise ConfigError. An integer is
    accepted where a float is expected (YAML writes ``1`` for ``1.0``)."""
    if isinstance(default, bool):
        if isinstance(value, bool):
            return value
    elif isinstance(default, int):
        if isinstance(value, int) and not isinstance(value, bool):
            return int(value)
    elif isinstance(default, float):
        if isinstance(value, (int, float)) and not isinstance(value, bool):
            return float(value)
    elif isinstance(default, str):
        if isinstance(value, str):
            return value
    elif isinstance(default, (list, tuple)):
        if isinstance(value, (list, tuple)) or hasattr(value, 'tolist'):
            items = list(value.tolist() if hasattr(value, 'tolist') else value)
            if default and isinstance(default[0], float):
                if all(isinstance(i, (int, float)) and not isinstance(i, bool) for i in items):
                    return [float(i) for i in items]
            elif default and isinstance(default[0], bool):
                if all(isinstance(i, bool) for i in items):
                    return items
            elif default and isinstance(default[0], int):
                if all(isinstance(i, int) and not isinstance(i, bool) for i in items):
                    return [int(i) for i in items]
            elif default and isinstance(default[0], str):
                if all(isinstance(i, str) for i in items):
                    return items
            else:
                return items
    element = ' of ' + _type_name(default[0]) \
        if isinstance(default, (list, tuple)) and default else ''
    raise ConfigError(f'{where}: expected {_type_name(default)}{element}, got '
                      f'{_type_name(value)} {value!r}')


def check_value(where: str, default: Any, raw: Any, min_value: float | None = None,
                max_value: float | None = None, choices: Iterable[Any] | None = None) -> Any:
    """``raw`` coerced to ``default``'s type, finite, within [min_value, max_value] (a number or
    every element of a numeric list, inclusive) and among ``choices``; ConfigError naming
    ``where`` otherwise."""
    value = coerce(where, default, raw)
    numbers = value if isinstance(value, list) else [value]
    for v in numbers:
        if isinstance(v, (int, float)) and not isinstance(v, bool):
            if not math.isfinite(v):
                raise ConfigError(f'{where}: value {v} is not a finite number')
            if min_value is not None and v < min_value:
                raise ConfigError(f'{where}: {v} is below the minimum {min_value}')
            if max_value is not None and v > max_value:
                raise ConfigError(f'{where}: {v} is above the maximum {max_value}')
    if choices is not None:
        choices = list(choices)
        if value not in choices:
            raise ConfigError(f'{where}: {value!r} is not one of {choices}')
    return value
