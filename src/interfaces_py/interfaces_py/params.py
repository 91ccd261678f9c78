"""Typed, validated ROS parameters.

``declare`` is the one way our nodes declare a parameter: it attaches a descriptor (description,
range) so introspection shows it, accepts an integer where a float is expected (YAML writes ``1``
for ``1.0``), and raises ``ConfigError`` naming the node and the parameter when the value has the
wrong type or is out of range. ``reject_unknown`` catches typos in parameter files: rclpy silently
ignores an override nobody declares, which would leave a misspelt setting at its default.
"""

from __future__ import annotations

from typing import Any, Iterable

from rcl_interfaces.msg import ParameterDescriptor

from .errors import ConfigError

_ALWAYS_KNOWN = ('use_sim_time', 'start_type_description_service')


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


def _coerce(where: str, default: Any, value: Any) -> Any:
    """Return ``value`` converted to the type of ``default`` or raise ConfigError."""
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
    raise ConfigError(f'{where}: expected {_type_name(default)}'
                      f'{" of " + _type_name(default[0]) if isinstance(default, (list, tuple)) and default else ""}'
                      f', got {_type_name(value)} {value!r}')


def declare(node, name: str, default: Any, description: str, *, min_value: float | None = None,
            max_value: float | None = None, choices: Iterable[Any] | None = None,
            read_only: bool = True) -> Any:
    """Declare parameter ``name`` on ``node`` and return its validated value.

    ``default`` fixes the type (float, int, bool, str or a non-empty list of one of them).
    ``min_value``/``max_value`` bound a number or every element of a numeric list (inclusive).
    """
    where = f'parameter {node.get_fully_qualified_name()}.{name}'
    rng = ''
    if min_value is not None or max_value is not None:
        rng = f' [{min_value if min_value is not None else "-inf"}, ' \
              f'{max_value if max_value is not None else "inf"}]'
    if choices is not None:
        choices = list(choices)
        rng += f' one of {choices}'
    descriptor = ParameterDescriptor(description=description + rng, dynamic_typing=True,
                                     read_only=read_only)
    raw = node.declare_parameter(name, default, descriptor).value
    value = _coerce(where, default, raw)
    numbers = value if isinstance(value, list) else [value]
    for v in numbers:
        if isinstance(v, (int, float)) and not isinstance(v, bool):
            if v != v or v in (float('inf'), float('-inf')):
                raise ConfigError(f'{where}: value {v} is not a finite number')
            if min_value is not None and v < min_value:
                raise ConfigError(f'{where}: {v} is below the minimum {min_value}')
            if max_value is not None and v > max_value:
                raise ConfigError(f'{where}: {v} is above the maximum {max_value}')
    if choices is not None and value not in choices:
        raise ConfigError(f'{where}: {value!r} is not one of {choices}')
    return value


def reject_unknown(node, ignore_prefixes: Iterable[str] = ('qos_overrides.',)) -> None:
    """Raise ConfigError when a parameter file or ``-p`` set a parameter ``node`` never declared."""
    declared = set(node._parameters)  # rclpy keeps declared parameters here
    overrides = set(getattr(node, '_parameter_overrides', {}))
    unknown = sorted(n for n in overrides - declared - set(_ALWAYS_KNOWN)
                     if not any(n.startswith(p) for p in ignore_prefixes))
    if unknown:
        known = ', '.join(sorted(declared - set(_ALWAYS_KNOWN)))
        raise ConfigError(f'node {node.get_fully_qualified_name()}: unknown parameter(s) '
                          f'{", ".join(unknown)} (a typo?). Known parameters: {known}')


def yield_to_scenario(node, binding, current: dict[str, Any]) -> dict[str, Any]:
    """The effective values of the parameters ``binding`` (a scenario_binding.NodeBinding) decides:
    the scenario's. ``current`` holds the values the node declared (parameter file or default);
    one that differs yields, with a warning naming both, since a parameter file holds
    site-independent defaults (the orchestrator has already refused explicit contradictions).
    Every bound value is logged once with its source, so a log says which site a node ran."""
    from .scenario_binding import format_value, same_value

    out = dict(current)
    log = node.get_logger()
    for name, bound in binding.values.items():
        unset = current.get(name) in ([], ())      # an empty list: "not set" (no layout)
        if name in current and not unset and not same_value(current[name], bound.value):
            log.warning(f'parameter {name} = {format_value(current[name])} (parameter file or '
                        f'default) yields to the scenario: {format_value(bound.value)} from '
                        f'{bound.source}')
        out[name] = bound.value
    if binding.values:
        log.info('from the scenario: ' + '; '.join(
            f'{n} = {format_value(b.value)} ({b.source})' for n, b in binding.values.items()))
    for note in binding.notes:
        log.info(note)
    return out
