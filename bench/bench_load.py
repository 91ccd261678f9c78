#!/usr/bin/env python3
"""System and load benchmark: the running graph of any system file, one robot or several.

``--system config/system_default.yaml`` measures the default single-robot system (issue 5's
targets: latency, CPU of the whole system); the default four-robot file measures the load of
several robots sharing the beacons and the IR-LPS cell on one machine.

A script that prints figures, not a test. It runs ``beams-system run`` on a multi-robot system
file (default ``config/four_robots.yaml``: 4 robots x (robot_sim, turret sensor, localization),
5 beacon nodes and one time-slotted IR-LPS receivers node) and measures on the live graph, over a
steady window that starts ``--warmup`` seconds after the system is up:

- pose rate per robot: ``<ns>/localization/pose`` messages received by this script / window;
  also the DPOA batch rate (expected 1 / (slots per cycle x slot_s)) and the bearings rate;
- RSS per process at the window's start and end (a leak shows as growth over a long window);
- CPU per node process: psutil ``cpu_times`` (user + system) of every child of the orchestrator,
  sampled at the start and the end of the window, in % of one core (100 % = one core busy);
  the orchestrator (its monitor node scores every robot) and this script are listed too;
- end-to-end latency, bearings -> pose. Method: every message carries its DDS source timestamp
  (the publisher's clock at ``publish``; all processes share this machine's clock). The
  localization fuses a bearings batch in one callback that publishes the pose and then, when the
  batch began a new revolution, the previous revolution's triangulated fix
  (``<ns>/beams/triangulated_pose``). So for each bearings message B, the first fix F published
  after B marks B's callback, and the last pose P published before F is the pose that includes
  B: latency = t_pub(P) - t_pub(B). Batches without a fix (the turret publishes each detection
  as it is decoded: about one message in four begins a revolution) are left out; the
  localization's own figure (every fused message) is printed too. The same pairs measured
  with this script's receive times (``time.time_ns()`` in the callbacks) are printed as well:
  they add this script's own scheduling delay. For comparison, the latency the localization
  nodes report themselves in /diagnostics (source timestamp of the fused message -> pose
  publication) is printed when present.

    ROS_DOMAIN_ID=163 .venv/bin/python bench/bench_load.py [--system config/four_robots.yaml]
        [--duration 60] [--warmup 5] [--json]
"""

from __future__ import annotations

import argparse
import bisect
import json
import os
import platform
import subprocess
import sys
import tempfile
import threading
import time
from pathlib import Path

import numpy as np
import psutil

REPO = Path(__file__).resolve().parents[1]


def _node_label(proc: psutil.Process) -> str:
    """``/robot1/localization`` from a node process' ``-r __ns:=`` and ``-r __node:=``."""
    try:
        argv = proc.cmdline()
    except psutil.Error:
        return f'pid {proc.pid}'
    node = ns = None
    for a in argv:
        if a.startswith('__node:='):
            node = a.split(':=', 1)[1]
        elif a.startswith('__ns:='):
            ns = a.split(':=', 1)[1]
    if node is None:
        return Path(argv[1] if len(argv) > 1 else argv[0]).name
    return (ns or '/').rstrip('/') + '/' + node


def _rss_mb(procs: dict[int, psutil.Process]) -> dict[int, float]:
    """Resident set size of each process [MB]."""
    out = {}
    for pid, p in procs.items():
        try:
            out[pid] = p.memory_info().rss / 1e6
        except psutil.Error:
            pass
    return out


def _cpu_seconds(procs: dict[int, psutil.Process]) -> dict[int, float]:
    out = {}
    for pid, p in procs.items():
        try:
            t = p.cpu_times()
            out[pid] = t.user + t.system
        except psutil.Error:
            pass
    return out


def _latencies(bearings: list[int], fixes: list[int], poses: list[int]) -> np.ndarray:
    """t(P) - t(B) [ms] for each bearings message B (times in ns, sorted) whose callback
    published a revolution fix F (the localization publishes the refined pose P first, then
    F): F = first fix after B, P = last pose before F; B is skipped when F is not before the
    next bearings."""
    out = []
    for i, b in enumerate(bearings):
        j = bisect.bisect_right(fixes, b)
        if j == len(fixes):
            break
        f = fixes[j]
        if i + 1 < len(bearings) and f > bearings[i + 1]:
            continue                               # this batch gave no fix
        k = bisect.bisect_right(poses, f) - 1
        if k < 0 or poses[k] < b:
            continue                               # no pose between B and F
        out.append((poses[k] - b) * 1e-6)
    return np.array(out)


def _stats(ms: np.ndarray) -> str:
    if ms.size == 0:
        return 'n/a'
    return (f'median {np.median(ms):6.2f}  p95 {np.percentile(ms, 95):6.2f}  '
            f'max {ms.max():7.2f} ms  (n={ms.size})')


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__,
                                 formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument('--system', default=str(REPO / 'config' / 'four_robots.yaml'))
    ap.add_argument('--duration', type=float, default=60.0, help='measured window [s]')
    ap.add_argument('--warmup', type=float, default=5.0,
                    help='seconds after the system is up before the window starts')
    ap.add_argument('--domain-id', default=os.environ.get('ROS_DOMAIN_ID', '163'))
    ap.add_argument('--json', action='store_true', help='also print the figures as JSON')
    args = ap.parse_args()

    from beams_system.system_file import load_system
    spec = load_system(args.system)
    robots = list(spec.robots) or ['/']

    env = dict(os.environ, ROS_AUTOMATIC_DISCOVERY_RANGE='LOCALHOST',
               ROS_DOMAIN_ID=str(args.domain_id))
    os.environ.update(ROS_AUTOMATIC_DISCOVERY_RANGE='LOCALHOST', ROS_DOMAIN_ID=str(args.domain_id))
    tmp = Path(tempfile.mkdtemp(prefix='bench-load-'))
    os.environ.setdefault('ROS_LOG_DIR', str(tmp / 'bench_log'))
    report_path = tmp / 'report.json'
    run_s = args.warmup + args.duration + 1.0
    orch = subprocess.Popen([str(Path(sys.executable).parent / 'beams-system'), 'run',
                             '--system', str(args.system), '--duration', f'{run_s:g}',
                             '--report', str(report_path), '--log-dir', str(tmp / 'log')],
                            env=env, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True)
    up = threading.Event()
    lines: list[str] = []

    def read() -> None:
        for line in orch.stdout:
            lines.append(line)
            if 'system up' in line:
                up.set()
    reader = threading.Thread(target=read, daemon=True)
    reader.start()

    import rclpy
    from diagnostic_msgs.msg import DiagnosticArray
    from geometry_msgs.msg import PoseWithCovarianceStamped
    from sensor_msgs.msg import PointCloud2

    from interfaces_py import qos, topics

    rclpy.init()
    node = rclpy.create_node('bench_load')
    recording = threading.Event()
    # Per robot and stream: (source timestamp ns, receive time ns) of each message.
    streams = {r: {k: [] for k in ('bearings', 'fix', 'pose', 'dpoa')} for r in robots}
    diag: dict[str, dict[str, str]] = {}

    def recorder(robot: str, kind: str):
        def cb(msg, info) -> None:
            if recording.is_set():
                streams[robot][kind].append((int(info.get('source_timestamp', 0)),
                                             time.time_ns()))
        return cb

    def join(ns: str, name: str) -> str:
        return ns.rstrip('/') + '/' + name
    for r in robots:
        node.create_subscription(PointCloud2, join(r, topics.BEARINGS), recorder(r, 'bearings'),
                                 qos.SENSOR_SUB)
        node.create_subscription(PointCloud2, join(r, topics.DPOA), recorder(r, 'dpoa'),
                                 qos.SENSOR_SUB)
        node.create_subscription(PoseWithCovarianceStamped, join(r, topics.TRIANGULATED_POSE),
                                 recorder(r, 'fix'), qos.RELIABLE)
        node.create_subscription(PoseWithCovarianceStamped, join(r, topics.POSE),
                                 recorder(r, 'pose'), qos.RELIABLE)

    def on_diag(msg) -> None:
        for st in msg.status:
            diag[st.name] = {kv.key: kv.value for kv in st.values}
    node.create_subscription(DiagnosticArray, topics.DIAGNOSTICS, on_diag, qos.RELIABLE)

    def spin_for(seconds: float) -> None:
        end = time.monotonic() + seconds
        while time.monotonic() < end and orch.poll() is None:
            rclpy.spin_once(node, timeout_sec=0.02)

    deadline = time.monotonic() + spec.startup_timeout_s + 10.0
    while not up.is_set() and time.monotonic() < deadline and orch.poll() is None:
        rclpy.spin_once(node, timeout_sec=0.1)
    if not up.is_set():
        print(''.join(lines))
        print('bench_load: the system did not come up', file=sys.stderr)
        orch.kill()
        return 1
    spin_for(args.warmup)

    me = psutil.Process()
    procs = {p.pid: p for p in psutil.Process(orch.pid).children(recursive=True)}
    procs[orch.pid] = psutil.Process(orch.pid)
    procs[me.pid] = me
    labels = {pid: _node_label(p) for pid, p in procs.items()}
    labels[orch.pid] = 'beams-system (orchestrator + monitor)'
    labels[me.pid] = 'bench_load (this script)'
    cpu0, wall0, rss0 = _cpu_seconds(procs), time.monotonic(), _rss_mb(procs)
    recording.set()
    spin_for(args.duration)
    recording.clear()
    cpu1, wall1, rss1 = _cpu_seconds(procs), time.monotonic(), _rss_mb(procs)
    window = wall1 - wall0

    orch.wait(timeout=120)
    reader.join(timeout=10)
    code = orch.returncode
    node.destroy_node()
    rclpy.try_shutdown()
    report = json.loads(report_path.read_text()) if report_path.is_file() else {}

    cpu = {labels[pid]: 100.0 * (cpu1[pid] - cpu0[pid]) / window
           for pid in cpu0 if pid in cpu1}
    figures: dict = {'machine': {'cpus': psutil.cpu_count(), 'platform': platform.platform(),
                                 'python': platform.python_version()},
                     'system_file': str(args.system), 'window_s': window,
                     'orchestrator_exit_code': code, 'processes': len(cpu),
                     'cpu_percent_of_one_core': dict(sorted(cpu.items())),
                     'cpu_total_percent_of_one_core': sum(cpu.values()),
                     # RSS at the window's start and end: a node that leaks grows here
                     'rss_mb': {labels[pid]: {'start': rss0[pid], 'end': rss1[pid],
                                              'growth': rss1[pid] - rss0[pid]}
                                for pid in rss0 if pid in rss1},
                     'robots': {}}
    for r in robots:
        st = streams[r]
        src = {k: sorted(s for s, _ in v) for k, v in st.items()}
        rcv = {k: sorted(t for _, t in v) for k, v in st.items()}
        rep = report.get('robots', {}).get(r, {})
        lat_src = _latencies(src['bearings'], src['fix'], src['pose'])
        lat_rcv = _latencies(rcv['bearings'], rcv['fix'], rcv['pose'])
        loc_diag = next((v for k, v in diag.items() if k.startswith(r.rstrip('/') + '/')
                         and 'bearings_to_pose_latency_ms.median' in v), None) \
            or next((v for k, v in diag.items() if r.strip('/') in k
                     and 'bearings_to_pose_latency_ms.median' in v), {})
        figures['robots'][r] = {
            'pose_rate_hz': len(st['pose']) / window,
            'bearings_rate_hz': len(st['bearings']) / window,
            'dpoa_batch_rate_hz': len(st['dpoa']) / window,
            'latency_publish_ms': {'median': _q(lat_src, 50), 'p95': _q(lat_src, 95),
                                   'max': _q(lat_src, 100), 'n': int(lat_src.size)},
            'latency_receive_ms': {'median': _q(lat_rcv, 50), 'p95': _q(lat_rcv, 95),
                                   'max': _q(lat_rcv, 100), 'n': int(lat_rcv.size)},
            'localization_reported_bearings_latency_ms': {
                k.split('.', 1)[1]: float(v) for k, v in loc_diag.items()
                if k.startswith('bearings_to_pose_latency_ms.')},
            'position_rmse_m': rep.get('position_rmse_m'),
            'heading_rmse_rad': rep.get('heading_rmse_rad')}
        figures['robots'][r]['_lat'] = (lat_src, lat_rcv)

    print(f'\nbench_load: {args.system}, window {window:.1f} s after {args.warmup:g} s warm-up; '
          f'{psutil.cpu_count()} CPUs, {platform.platform()}; orchestrator exit {code}')
    print('\nper robot:')
    for r, f in figures['robots'].items():
        lat_src, lat_rcv = f.pop('_lat')
        rmse = f['position_rmse_m']
        print(f'  {r}: pose {f["pose_rate_hz"]:.1f} Hz, bearings {f["bearings_rate_hz"]:.2f} Hz,'
              f' DPOA {f["dpoa_batch_rate_hz"]:.2f} Hz, position RMSE '
              + ('n/a' if rmse is None else f'{rmse * 100:.3f} cm'))
        print(f'    bearings -> pose latency (publish times): {_stats(lat_src)}')
        print(f'    bearings -> pose latency (receive times): {_stats(lat_rcv)}')
        own = f['localization_reported_bearings_latency_ms']
        if own:
            print(f'    as the localization reports it:          median {own.get("median", 0):6.2f}'
                  f'  p95 {own.get("p95", 0):6.2f} ms')
    cell = diag.get('irlps_receivers: cell')
    if cell:
        figures['irlps_cell'] = cell
        slot_ms = float(cell.get('slot_s', 0)) * 1e3
        print(f'\nIR-LPS cell: {cell.get("slot_order")} in {slot_ms:g} ms slots, F4 residual '
              f'at readout {cell.get("f4_settle_residual")}; slots measured '
              f'{cell.get("slots_measured")}, missed (no pose) {cell.get("slots_missed")}, '
              f'skipped (late) {cell.get("slots_skipped_late")}')
        for r in robots:
            st = diag.get(f'irlps_receivers: {r}', {})
            if st:
                print(f'  {r}: planned {float(st.get("planned_rate_hz", 0)):.2f} Hz, published '
                      f'{float(st.get("publish_rate_hz", 0)):.2f} Hz, readouts without a pair '
                      f'(CI < 2) {st.get("slots_without_pair")}, missed '
                      + (', '.join(f'{k.split(".", 1)[1]} {v}' for k, v in st.items()
                                   if k.startswith('slots_missed.')) or '0'))
    print('\nCPU, % of one core, over the window:')
    for name, pct in sorted(cpu.items(), key=lambda kv: -kv[1]):
        print(f'  {pct:6.1f} %  {name}')
    print(f'  {figures["cpu_total_percent_of_one_core"]:6.1f} %  total ({len(cpu)} processes; '
          f'{psutil.cpu_count()} cores = {100 * psutil.cpu_count()} %)')
    print('\nRSS, MB at the window\'s start -> end (growth):')
    for name, m in sorted(figures['rss_mb'].items(), key=lambda kv: -kv[1]['end']):
        print(f'  {m["start"]:7.1f} -> {m["end"]:7.1f} ({m["growth"]:+6.2f})  {name}')
    if args.json:
        print(json.dumps(figures, indent=2))
    if code != 0:
        print(''.join(lines[-30:]))
    return 0 if code == 0 else 1


def _q(ms: np.ndarray, q: float):
    return float(np.percentile(ms, q)) if ms.size else None


if __name__ == '__main__':
    sys.exit(main())
