"""``beams-bag``: record, replay and inspect rosbag2 recordings (``ros2 bag`` has no wheel).

    beams-bag record DIR [--topics T ...] [--duration S] [--system-topics [NS ...]]
                        every topic of the running graph (or the listed ones) into DIR
                        (metadata.yaml + MCAP), until SIGINT/SIGTERM or --duration
    beams-bag play DIR [--rate R] [--topics T ...] [--start S] [--delay S] [--clock-hz HZ]
                       [--wait-for-subscribers S]
                        republish with the original stamps and publish /clock (nodes run
                        with use_sim_time follow it); a progress bar on a terminal
    beams-bag info DIR [--json]
                        topics, types, message counts, QoS, time span

Anything after ``--ros-args`` goes to rclpy (``-r __node:=NAME``, ``-p use_sim_time:=true``).
Exit codes: 0 done, 1 failure, 2 bad input (the message names the path or option).
"""

from __future__ import annotations

import argparse
import json
import os
import sys
import time
from pathlib import Path

from interfaces_py.errors import ConfigError
from interfaces_py.progress import add_progress_arguments, progress
from interfaces_py.runner import dump_stacks_on_sigusr1, shut_down, stop_on_signals

EXIT_BAD_INPUT = 2


def _parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(prog='beams-bag', description=__doc__,
                                formatter_class=argparse.RawDescriptionHelpFormatter)
    sub = p.add_subparsers(dest='command', required=True)
    rec = sub.add_parser('record', help='record the running graph into a new rosbag2 directory')
    rec.add_argument('dir', type=Path, help='the recording directory to create (must not exist)')
    rec.add_argument('--topics', nargs='+', default=None, metavar='TOPIC',
                     help='record only these topics (default: every topic)')
    rec.add_argument('--duration', type=float, default=None,
                     help='stop after S seconds (default: until SIGINT/SIGTERM)')
    rec.add_argument('--system-topics', nargs='*', default=None, metavar='NAMESPACE',
                     help='subscribe to this project\'s own topics (for these robot namespaces, '
                          'default /) from the start rather than once discovered, so a node\'s '
                          'first messages are not lost (beams-system run --record does)')
    play = sub.add_parser('play', help='republish a recording with /clock')
    play.add_argument('dir', type=Path, help='a rosbag2 directory (with metadata.yaml)')
    play.add_argument('--rate', type=float, default=1.0, help='speed factor (default 1)')
    play.add_argument('--topics', nargs='+', default=None, metavar='TOPIC',
                      help='play only these topics (default: every recorded topic)')
    play.add_argument('--start', type=float, default=0.0, metavar='S',
                      help='start S seconds into the recording (latched topics still delivered)')
    play.add_argument('--delay', type=float, default=1.0, metavar='S',
                      help='publish only /clock, at the start time, for S seconds before the '
                           'first message (after --wait-for-subscribers; default 1)')
    play.add_argument('--wait-for-subscribers', type=float, default=0.0, metavar='S',
                      help='before playing, wait up to S seconds until every played topic and '
                           '/clock has a subscriber (default 0: only --delay)')
    play.add_argument('--clock-hz', type=float, default=100.0,
                      help='/clock rate in wall time (default 100; also before every message)')
    play.add_argument('--json', action='store_true',
                      help='print a JSON summary of what was published on stdout')
    add_progress_arguments(play)
    info = sub.add_parser('info', help='what a recording holds')
    info.add_argument('dir', type=Path)
    info.add_argument('--json', action='store_true')
    return p


def _split_ros_args(argv: list[str]) -> tuple[list[str], list[str]]:
    if '--ros-args' in argv:
        i = argv.index('--ros-args')
        return argv[:i], argv[i:]
    return argv, []


def format_info(info) -> str:
    lines = [f'path:        {info.path}',
             f'storage:     {info.storage} (rosbag2 version {info.version}), '
             f'{", ".join(f.name for f in info.storage_files)}, {info.size_bytes / 1e6:.2f} MB',
             f'duration:    {info.duration_s:.3f} s',
             f'start:       {info.start_ns * 1e-9:.6f} (log time, s since the epoch)',
             f'messages:    {info.message_count}',
             'topics:']
    width = max((len(t) for t in info.topics), default=0)
    for t in sorted(info.topics.values(), key=lambda t: t.name):
        flags = ', '.join(f for f, on in (('latched', t.latched), ('best effort', t.best_effort))
                          if on)
        lines.append(f'  {t.name.ljust(width)}  {t.count:7d}  {t.type}'
                     + (f'  ({flags})' if flags else ''))
    return '\n'.join(lines)


def _stop_on_signals():
    """SIGINT/SIGTERM -> a flag the loops poll (the nodes' own handler: it never raises, an
    exception from a handler could land inside rclpy); SIGUSR1 prints the stacks, as a node's."""
    stop = stop_on_signals()
    dump_stacks_on_sigusr1()
    return lambda: stop.signal is not None


def _drain(executor, recorder, quiet_s: float = 0.2, max_s: float = 2.0) -> None:
    """Write what already arrived before closing: messages a publisher saw acknowledged can still
    wait in the subscription queues. Spin until nothing new came for ``quiet_s`` (at most
    ``max_s``)."""
    end = time.monotonic() + max_s
    last, quiet_since = -1, time.monotonic()
    while time.monotonic() < end:
        executor.spin_once(timeout_sec=0.02)
        total = sum(recorder.counts.values())
        if total != last:
            last, quiet_since = total, time.monotonic()
        elif time.monotonic() - quiet_since >= quiet_s:
            return


def _record(args, ros_args: list[str]) -> int:
    import rclpy
    from rclpy.signals import SignalHandlerOptions

    from interfaces_py.runner import make_executor

    from .recorder import Recorder, system_topics

    if args.duration is not None and args.duration <= 0:
        raise ConfigError(f'--duration {args.duration:g}: must be > 0')
    if args.dir.exists():
        raise ConfigError(f'{args.dir}: exists already; a recording is never overwritten: give '
                          f'a new directory')
    rclpy.init(args=['beams-bag'] + ros_args, signal_handler_options=SignalHandlerOptions.NO)
    stopped = _stop_on_signals()
    node = executor = None
    try:
        print(f'[beams-bag] recording into {args.dir}'
              + (f' for {args.duration:g} s' if args.duration else ' until SIGINT'),
              file=sys.stderr, flush=True)
        expected = None if args.system_topics is None else \
            system_topics(args.system_topics or ['/'])
        node = Recorder(args.dir, args.topics, expected=expected)
        executor = make_executor()
        executor.add_node(node)
        t_end = None if args.duration is None else time.monotonic() + args.duration
        while rclpy.ok() and not stopped() and (t_end is None or time.monotonic() < t_end):
            executor.spin_once(timeout_sec=0.1)
        _drain(executor, node)
        node.close()
        total = sum(node.counts.values())
        print(f'[beams-bag] recorded {total} messages on {len(node.connections)} topics into '
              f'{args.dir}', file=sys.stderr, flush=True)
    finally:
        shut_down(node, executor)
    return 0


def _play(args, ros_args: list[str]) -> int:
    import rclpy
    from rclpy.signals import SignalHandlerOptions

    from .player import Player, check_play

    check_play(args.dir, args.topics, args.rate, args.start, args.delay, args.clock_hz,
               args.wait_for_subscribers)
    rclpy.init(args=['beams-bag'] + ros_args, signal_handler_options=SignalHandlerOptions.NO)
    stopped = _stop_on_signals()
    node = None
    try:
        node = Player(args.dir, args.topics, rate=args.rate, start_s=args.start,
                      delay_s=args.delay, clock_hz=args.clock_hz,
                      wait_for_subscribers_s=args.wait_for_subscribers)
        print(f'[beams-bag] playing {args.dir} ({node.info.duration_s - args.start:.1f} s of '
              f'recording, {len(node.topics)} topics) at rate {args.rate:g} with /clock',
              file=sys.stderr, flush=True)
        with progress(node.message_total(), 'beams-bag play', args.progress, 'msg') as step:
            result = node.play(stopped, step)
        if args.wait_for_subscribers and node.unmatched:
            print(f'[beams-bag] warning: no subscriber on {", ".join(node.unmatched)} after '
                  f'{args.wait_for_subscribers:g} s: played anyway', file=sys.stderr, flush=True)
        print(f'[beams-bag] published {sum(result.published.values())} messages in '
              f'{result.wall_s:.2f} s' + (' (interrupted)' if result.interrupted else ''),
              file=sys.stderr, flush=True)
        if args.json:
            print(json.dumps(result.as_dict(), indent=2))
    finally:
        shut_down(node)
    return 0


def main(argv: list[str] | None = None) -> int:
    argv = list(sys.argv[1:] if argv is None else argv)
    own, ros_args = _split_ros_args(argv)
    args = _parser().parse_args(own)
    os.environ['ROS_AUTOMATIC_DISCOVERY_RANGE'] = 'LOCALHOST'   # DDS stays on loopback
    try:
        if args.command == 'info':
            from .recording import recording_info

            info = recording_info(args.dir)
            print(json.dumps(info.as_dict(), indent=2) if args.json else format_info(info))
            return 0
        if args.command == 'record':
            return _record(args, ros_args)
        return _play(args, ros_args)
    except ConfigError as exc:
        print(f'beams-bag {args.command}: {exc}', file=sys.stderr)
        return EXIT_BAD_INPUT


if __name__ == '__main__':
    sys.exit(main())
