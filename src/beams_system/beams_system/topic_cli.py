"""``beams-topic``: list topics and echo messages (the ``ros2`` CLI has no wheel).

    beams-topic list [--wait S]
    beams-topic echo TOPIC [--count N] [--timeout S]

``echo`` decodes our PointCloud2 layouts (beacons, bearings, dpoa, edges) into readable rows and
prints any other message as indented fields. It subscribes with a QoS compatible with every
publisher of the topic (transient_local when they latch, best effort otherwise).
"""

from __future__ import annotations

import argparse
import os
import sys
import time

from interfaces_py import layouts

from .recording import message_class


def _layout_for(topic: str):
    for layout in layouts.ALL_LAYOUTS:
        suffix = layout.topic.lstrip('/')
        if topic.rstrip('/').endswith('/' + suffix) or topic.lstrip('/') == suffix:
            return layout
    return None


def format_message(msg, indent: int = 0) -> str:
    """Render a ROS message as indented ``field: value`` lines."""
    pad = '  ' * indent
    lines = []
    for name in msg.get_fields_and_field_types():
        value = getattr(msg, name)
        if hasattr(value, 'get_fields_and_field_types'):
            lines.append(f'{pad}{name}:')
            lines.append(format_message(value, indent + 1))
        elif isinstance(value, (list, tuple)) and value and \
                hasattr(value[0], 'get_fields_and_field_types'):
            lines.append(f'{pad}{name}:')
            for item in value:
                lines.append(f'{pad}- ')
                lines.append(format_message(item, indent + 1))
        else:
            text = repr(list(value)) if hasattr(value, 'tolist') or \
                isinstance(value, (list, tuple)) else repr(value)
            if len(text) > 200:
                text = text[:200] + f'... ({len(value)} items)'
            lines.append(f'{pad}{name}: {text}')
    return '\n'.join(lines)


def format_records(layout, msg) -> str:
    """Render a PointCloud2 of one of our layouts as a table of records."""
    from interfaces_py.conversions import stamp_to_seconds
    from interfaces_py.errors import LayoutError
    from interfaces_py.pointcloud import unpack

    head = f'stamp {stamp_to_seconds(msg.header.stamp):.6f} frame {msg.header.frame_id!r}'
    try:
        batch = unpack(layout, msg)
    except LayoutError as exc:
        return f'{head}\n  undecodable {layout.name} batch: {exc}'
    names = layout.names
    rows = [[_cell(rec[n]) for n in names] for rec in batch]
    widths = [max([len(n)] + [len(r[i]) for r in rows]) for i, n in enumerate(names)]
    out = [f'{head}, {len(batch)} {layout.name} record(s)',
           '  ' + ' '.join(n.rjust(w) for n, w in zip(names, widths))]
    out += ['  ' + ' '.join(c.rjust(w) for c, w in zip(r, widths)) for r in rows]
    return '\n'.join(out)


def _cell(v) -> str:
    if hasattr(v, 'dtype') and v.dtype.kind == 'f':
        return f'{float(v):.6g}'
    return str(v)


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog='beams-topic', description=__doc__,
                                     formatter_class=argparse.RawDescriptionHelpFormatter)
    sub = parser.add_subparsers(dest='command', required=True)
    lst = sub.add_parser('list', help='list topics with their types and publisher counts')
    lst.add_argument('--wait', type=float, default=2.0, help='discovery time budget (s)')
    echo = sub.add_parser('echo', help='print messages of a topic')
    echo.add_argument('topic')
    echo.add_argument('--count', type=int, default=0, help='stop after N messages (0: forever)')
    echo.add_argument('--timeout', type=float, default=0.0,
                      help='give up after S seconds without the wanted messages (0: never)')
    args = parser.parse_args(argv)

    os.environ.setdefault('ROS_AUTOMATIC_DISCOVERY_RANGE', 'LOCALHOST')
    import rclpy
    from rclpy.executors import ExternalShutdownException
    from rclpy.qos import DurabilityPolicy, QoSProfile, ReliabilityPolicy

    rclpy.init()
    node = rclpy.create_node('beams_topic_cli')
    code = 0
    try:
        if args.command == 'list':
            # Discovery is asynchronous: poll until the graph stops growing or the budget ends.
            # Our own node's topics (/rosout, /parameter_events) are there at once: the graph
            # counts as stable only once another node has been discovered (on a loaded machine
            # that took longer than the 0.6 s of stability, and the list came out empty).
            deadline, last, stable_since = time.monotonic() + args.wait, None, time.monotonic()
            while time.monotonic() < deadline:
                rclpy.spin_once(node, timeout_sec=0.1)
                names = node.get_topic_names_and_types()
                if names != last:
                    last, stable_since = names, time.monotonic()
                elif time.monotonic() - stable_since > 0.6 and names and \
                        len(node.get_node_names()) > 1:
                    break
            for name, types in node.get_topic_names_and_types():
                print(f'{name} [{", ".join(types)}] publishers={node.count_publishers(name)} '
                      f'subscribers={node.count_subscribers(name)}')
            return 0
        topic = args.topic if args.topic.startswith('/') else '/' + args.topic
        start = time.monotonic()
        infos = []
        while not infos:
            rclpy.spin_once(node, timeout_sec=0.1)
            infos = node.get_publishers_info_by_topic(topic)
            if args.timeout and time.monotonic() - start > args.timeout:
                print(f'beams-topic: no publisher on {topic} after {args.timeout} s',
                      file=sys.stderr)
                return 1
        type_name = infos[0].topic_type
        cls = message_class(type_name)
        latched = any(i.qos_profile.durability == DurabilityPolicy.TRANSIENT_LOCAL for i in infos)
        profile = QoSProfile(depth=64,
                             reliability=ReliabilityPolicy.RELIABLE if latched
                             else ReliabilityPolicy.BEST_EFFORT,
                             durability=DurabilityPolicy.TRANSIENT_LOCAL if latched
                             else DurabilityPolicy.VOLATILE)
        layout = _layout_for(topic) if type_name == 'sensor_msgs/msg/PointCloud2' else None
        received = [0]

        def on_msg(msg):
            received[0] += 1
            print(format_records(layout, msg) if layout is not None else format_message(msg))
            print('---', flush=True)

        node.create_subscription(cls, topic, on_msg, profile)
        while not args.count or received[0] < args.count:
            rclpy.spin_once(node, timeout_sec=0.1)
            if args.timeout and time.monotonic() - start > args.timeout:
                print(f'beams-topic: {received[0]} of {args.count} message(s) on {topic} within '
                      f'{args.timeout} s', file=sys.stderr)
                code = 1
                break
    except (KeyboardInterrupt, ExternalShutdownException):
        pass
    finally:
        node.destroy_node()
        rclpy.try_shutdown()
    return code


if __name__ == '__main__':
    sys.exit(main())
