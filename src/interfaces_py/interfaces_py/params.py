"""Typed, validated ROS parameters.

``declare`` is the one way our nodes declare a parameter (``declare_schema``: a node's whole
table, ``interfaces_py.param_schema``): it attaches a descriptor (description, range) so
introspection shows it, accepts an integer where a float is expected (YAML writes ``1`` for
``1.0``), and raises ``ConfigError`` naming the node and the parameter when the value has the
wrong type or is out of range. ``reject_unknown`` catches typos in parameter files: rclpy silently
ignores an override nobody declares, which would leave a misspelt setting at its default.
"""

from __future__ import annotations

from typing import Any, Iterable

from rcl_interfaces.msg import ParameterDescriptor

from .param_schema import (ALWAYS_KNOWN, ParamSchema, check_value, describe,
                           unknown_parameters_error)


def declare(node, name: str, default: Any, description: str, *, min_value: float | None = None,
            max_value: float | None = None, choices: Iterable[Any] | None = None,
            read_only: bool = True) -> Any:
    """Declare parameter ``name`` on ``node`` and return its validated value.

    ``default`` fixes the type (float, int, bool, str or a non-empty list of one of them).
    ``min_value``/``max_value`` bound a number or every element of a numeric list (inclusive).
    """
    where = f'parameter {node.get_fully_qualified_name()}.{name}'
    if choices is not None:
        choices = list(choices)
    descriptor = ParameterDescriptor(description=describe(description, min_value, max_value,
                                                          choices),
                                     dynamic_typing=True, read_only=read_only)
    raw = node.declare_parameter(name, default, descriptor).value
    return check_value(where, default, raw, min_value, max_value, choices)


def declare_schema(node, schema: ParamSchema, *, reject: bool = True) -> dict[str, Any]:
    """Declare every parameter of ``schema`` on ``node`` in table order (``declare``: the
    descriptor, the ConfigError naming a bad one, each ``check`` as soon as its value is known);
    then, with ``reject``, refuse an override the table does not have (``reject_unknown``).
    The values by name, as ``schema.resolve`` gives them offline."""
    where = f'parameter {node.get_fully_qualified_name()}'
    values: dict[str, Any] = {}
    for p in schema:
        value = declare(node, p.name, p.default_for(values), p.description,
                        min_value=p.min_value, max_value=p.max_value, choices=p.choices,
                        read_only=p.read_only)
        values[p.name] = p.validate(where, value, values) if p.check is not None else value
    if reject:
        reject_unknown(node)
    return values


def reject_unknown(node, ignore_prefixes: Iterable[str] = ('qos_overrides.',)) -> None:
    """Raise ConfigError when a parameter file or ``-p`` set a parameter ``node`` never declared."""
    declared = set(node._parameters)  # rclpy keeps declared parameters here
    overrides = set(getattr(node, '_parameter_overrides', {}))
    unknown = sorted(n for n in overrides - declared - set(ALWAYS_KNOWN)
                     if not any(n.startswith(p) for p in ignore_prefixes))
    if unknown:
        raise unknown_parameters_error(node.get_fully_qualified_name(), unknown, declared)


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
