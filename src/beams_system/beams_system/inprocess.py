"""A system file's nodes composed in one process, on one executor (tests, notebooks, profiling).

The orchestrator starts each node of a system file as its own process with
``--ros-args --params-file ... -r __node:=... -p ...``. Here the same node classes are built in
this process with exactly those arguments (``NodeSpec.argv()`` without the command), so a test
runs what ``beams-system run`` runs — parameter files, the scenario binding, the ``--param``
overrides — only without the processes. DDS is still real: the nodes talk over the context's
middleware.
"""

from __future__ import annotations

import contextlib
import importlib
import inspect
from importlib import metadata
from typing import Callable

from .system_file import NodeSpec, SystemSpec


def node_class(spec: NodeSpec) -> type:
    """The rclpy Node subclass behind ``spec``'s console script (the class its ``main`` runs)."""
    from rclpy.node import Node

    dist = metadata.distribution(spec.package)
    for ep in dist.entry_points:
        if ep.group == 'console_scripts' and ep.name == spec.executable:
            main = ep.load()
            if hasattr(main, 'node_module'):       # interfaces_py.runner.lazy_main
                return getattr(importlib.import_module(main.node_module), main.node_class_name)
            module = importlib.import_module(ep.module)
            classes = [c for _, c in inspect.getmembers(module, inspect.isclass)
                       if issubclass(c, Node) and c is not Node and c.__module__ == module.__name__]
            if len(classes) == 1:
                return classes[0]
            raise LookupError(f'{ep.module} defines {len(classes)} Node classes; expected one')
    raise LookupError(f'package {spec.package} has no executable {spec.executable}')


def ros_arguments(spec: NodeSpec) -> list[str]:
    """The node's ``--ros-args ...`` exactly as the orchestrator passes them to its process."""
    return spec.argv()[len(spec.command):]


def compose(system: SystemSpec, context, executor) -> dict[str, object]:
    """Build every node of ``system`` on ``context``, add it to ``executor``: {fqn: node}."""
    nodes = {}
    for spec in system.nodes:
        node = node_class(spec)(context=context, cli_args=ros_arguments(spec))
        executor.add_node(node)
        nodes[spec.fqn] = node
    return nodes


@contextlib.contextmanager
def ros_session(domain_id: int | None = None):
    """A private, initialised rclpy Context and a SingleThreadedExecutor on it; on exit every
    node added to the executor is destroyed and the context shut down, whatever happened."""
    import rclpy
    from rclpy.context import Context
    from rclpy.executors import SingleThreadedExecutor

    context = Context()
    rclpy.init(context=context, domain_id=domain_id)
    executor = SingleThreadedExecutor(context=context)
    try:
        yield context, executor
    finally:
        for node in list(executor.get_nodes()):
            executor.remove_node(node)
            node.destroy_node()
        executor.shutdown()
        rclpy.try_shutdown(context=context)


def run(system: SystemSpec, duration_s: float, *, domain_id: int | None = None,
        warmup_s: float = 2.0, first_pose_timeout_s: float = 30.0,
        stop_when: Callable[[list], bool] | None = None,
        on_first_pose: Callable[[float], None] | None = None) -> dict:
    """Run ``system`` in this process for ``duration_s`` after the first fused pose of every
    robot (or less: until ``stop_when(diagnostics_history)`` is true, checked as the graph runs
    after that first pose; 'duration_s' in the result is how long it ran; ``on_first_pose`` is
    called with 'first_pose_s' as soon as it is known) and score it like
    ``beams-system run`` does (``SystemMonitor``): returns
    {'robots': {ns: summary, with the posterior CRLB and the efficiencies}, 'diagnostics':
    {status name: (level, message, {key: value})} (the latest), 'diagnostics_history':
    [(status name, level, message, values), ...] (all), 'truth': {ns: [(t, x, y, yaw), ...]},
    'estimates': {ns: [(t, x, y, yaw, var_x, var_y, var_yaw), ...]} (the published poses),
    'measurements': {ns: {'bearings': evaluation.bearing_records rows, 'dpoa':
    RangeDifferenceRecord list}}, 'beacons': {id: (x, y)}, 'first_pose_s': s, 'duration_s': s}.
    A private rclpy Context, always shut down."""
    import time

    from diagnostic_msgs.msg import DiagnosticArray

    from interfaces_py import qos, topics

    from .monitor import SystemMonitor
    from .supervisor import run_bound

    diagnostics: dict[str, tuple[int, str, dict]] = {}
    history: list[tuple[str, int, str, dict]] = []

    def on_diagnostics(msg: DiagnosticArray) -> None:
        for st in msg.status:
            level = st.level[0] if isinstance(st.level, bytes) else int(st.level)
            diagnostics[st.name] = (level, st.message, {kv.key: kv.value for kv in st.values})
            history.append((st.name, *diagnostics[st.name]))

    with ros_session(domain_id) as (context, executor):
        t0 = time.monotonic()
        compose(system, context, executor)
        robots = tuple(system.robots) or ('/',)
        monitor = SystemMonitor(robots=robots, warmup_s=warmup_s, context=context)
        monitor.create_subscription(DiagnosticArray, topics.DIAGNOSTICS, on_diagnostics,
                                    qos.RELIABLE)
        executor.add_node(monitor)

        def spin_until(predicate, deadline: float) -> bool:
            while not predicate():
                if time.monotonic() > deadline:
                    return False
                executor.spin_once(timeout_sec=0.02)
            return True

        first = spin_until(lambda: all(monitor.tracks[r].estimates for r in robots),
                           t0 + first_pose_timeout_s)
        first_pose_s = time.monotonic() - t0 if first else None
        if first and on_first_pose is not None:
            on_first_pose(first_pose_s)
        t_run = time.monotonic()
        spin_until(lambda: first and stop_when is not None and stop_when(history),
                   t_run + duration_s)
        ran_s = min(time.monotonic() - t_run, duration_s)
        summaries = {}
        for r in robots:    # scored like beams-system run, its posterior CRLB included
            summaries[r] = monitor.tracks[r].summary(ran_s)
            summaries[r].update(run_bound(system, monitor, r, monitor.tracks[r].errors())[0])
        return {'robots': summaries,
                'measurements': {r: {'bearings': list(monitor.bearing_log[r]),
                                     'dpoa': list(monitor.dpoa_log[r])} for r in robots},
                'beacons': dict(monitor.beacons),
                'diagnostics': diagnostics, 'diagnostics_history': history,
                'truth': {r: list(monitor.tracks[r].truth) for r in robots},
                'estimates': {r: list(monitor.tracks[r].estimates) for r in robots},
                'first_pose_s': first_pose_s, 'duration_s': ran_s}
