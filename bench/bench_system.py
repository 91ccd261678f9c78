#!/usr/bin/env python3
"""Benchmark of the running default system (a script, not a test).

Starts ``beams-system run`` on a system file for D seconds and measures, on the live graph:
- CPU per node process and in total, in % of one core (psutil cpu_times over the steady window
  after start-up, children of the orchestrator),
- resident memory per process,
- the end-to-end latency from a bearings / DPOA message leaving its driver (DDS source timestamp)
  to the publication of the pose that includes it, as the localization node measures it and
  reports in /diagnostics (median and 95th percentile),
- the pose rate and the accuracy figures of the run report.

    .venv/bin/python bench/bench_system.py [--system config/system_default.yaml] [--duration 60]
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import subprocess
import sys
import tempfile
import threading
import time
from pathlib import Path

import psutil

REPO = Path(__file__).resolve().parents[1]


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__,
                                 formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument('--system', default=str(REPO / 'config' / 'system_default.yaml'))
    ap.add_argument('--duration', type=float, default=60.0)
    ap.add_argument('--domain-id', default=os.environ.get('ROS_DOMAIN_ID', '201'))
    ap.add_argument('--json', action='store_true', help='print the figures as JSON')
    args = ap.parse_args()

    env = dict(os.environ, ROS_AUTOMATIC_DISCOVERY_RANGE='LOCALHOST', ROS_DOMAIN_ID=args.domain_id)
    os.environ.update(ROS_AUTOMATIC_DISCOVERY_RANGE='LOCALHOST', ROS_DOMAIN_ID=args.domain_id)
    tmp = Path(tempfile.mkdtemp(prefix='bench-system-'))
    report_path = tmp / 'report.json'
    orch = subprocess.Popen([str(Path(sys.executable).parent / 'beams-system'), 'run',
                             '--system', args.system, '--duration', str(args.duration),
                             '--report', str(report_path), '--log-dir', str(tmp / 'log')],
                            env=env, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True)
    up = threading.Event()
    lines: list[str] = []

    def read():
        for line in orch.stdout:
            lines.append(line)
            if 'system up' in line:
                up.set()
    reader = threading.Thread(target=read, daemon=True)
    reader.start()

    import rclpy
    from diagnostic_msgs.msg import DiagnosticArray
    rclpy.init()
    node = rclpy.create_node('bench_system')
    last_diag: dict[str, dict[str, str]] = {}

    def on_diag(msg):
        for st in msg.status:
            last_diag[st.name] = {kv.key: kv.value for kv in st.values}
    node.create_subscription(DiagnosticArray, '/diagnostics', on_diag, 50)

    deadline = time.monotonic() + 60
    while not up.is_set() and time.monotonic() < deadline and orch.poll() is None:
        rclpy.spin_once(node, timeout_sec=0.1)
    if not up.is_set():
        print(''.join(lines))
        print('bench: the system did not come up', file=sys.stderr)
        orch.kill()
        return 1
    settle = min(3.0, args.duration / 4)
    end_settle = time.monotonic() + settle
    while time.monotonic() < end_settle:
        rclpy.spin_once(node, timeout_sec=0.1)
    procs = {}
    for child in psutil.Process(orch.pid).children(recursive=True):
        try:
            cmd = child.cmdline()
            name = next((a.split(':=')[1] for a in cmd if a.startswith('__node:=')), child.name())
            ns = next((a.split(':=')[1] for a in cmd if a.startswith('__ns:=')), '/')
            procs[f'{ns.rstrip("/")}/{name}'] = (child, child.cpu_times())
        except (psutil.NoSuchProcess, psutil.AccessDenied):
            pass
    t0 = time.monotonic()
    window = args.duration - settle - 2.0
    while time.monotonic() - t0 < window:
        rclpy.spin_once(node, timeout_sec=0.1)
    elapsed = time.monotonic() - t0
    cpu, rss = {}, {}
    for name, (p, before) in procs.items():
        try:
            after = p.cpu_times()
            cpu[name] = 100.0 * ((after.user + after.system) - (before.user + before.system)) \
                / elapsed
            rss[name] = p.memory_info().rss / 2 ** 20
        except psutil.NoSuchProcess:
            cpu[name] = float('nan')
    while orch.poll() is None:
        rclpy.spin_once(node, timeout_sec=0.1)
    reader.join(timeout=10)
    node.destroy_node()
    rclpy.shutdown()
    report = json.loads(report_path.read_text()) if report_path.exists() else {}

    latency = {}
    for name, values in last_diag.items():
        if name.endswith('localization: pose'):
            robot = name.split(':')[0].rsplit('/', 1)[0] or '/'
            latency[robot] = {k: float(v) for k, v in values.items() if 'latency_ms' in k}
    figures = {
        'machine': f'{platform.processor() or platform.machine()}, {psutil.cpu_count()} logical '
                   f'CPUs, Python {platform.python_version()}',
        'system_file': args.system,
        'window_s': round(elapsed, 1),
        'cpu_percent_of_one_core': {k: round(v, 1) for k, v in sorted(cpu.items())},
        'cpu_percent_total': round(sum(v for v in cpu.values() if v == v), 1),
        'rss_mib': {k: round(v, 1) for k, v in sorted(rss.items())},
        'latency_ms': latency,
        'orchestrator_exit_code': orch.returncode,
        'robots': report.get('robots', {}),
    }
    if args.json:
        print(json.dumps(figures, indent=2))
        return 0
    print(f'machine: {figures["machine"]}')
    print(f'system: {args.system}, steady window {figures["window_s"]} s, '
          f'orchestrator exit {orch.returncode}')
    print('CPU (% of one core) and RSS per process:')
    for k, v in figures['cpu_percent_of_one_core'].items():
        print(f'  {k:32s} {v:6.1f} %   {figures["rss_mib"].get(k, float("nan")):6.1f} MiB')
    print(f'  {"total":32s} {figures["cpu_percent_total"]:6.1f} %')
    for robot, lat in latency.items():
        print(f'latency {robot}: ' + ', '.join(f'{k} {v:.2f}' for k, v in sorted(lat.items())))
    for robot, s in figures['robots'].items():
        print(f'robot {robot}: pose rate {s.get("pose_rate_hz", 0):.1f} Hz, position RMSE '
              f'{(s.get("position_rmse_m") or float("nan")) * 100:.3f} cm, heading RMSE '
              f'{(s.get("heading_rmse_rad") or float("nan")) * 57.2958:.3f} deg')
    return 0


if __name__ == '__main__':
    sys.exit(main())
