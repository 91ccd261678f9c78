"""Run a whole system: start every node process, wait until it is up, supervise, stop, report.

The orchestrator's exit code is 0 only if the system came up (every expected topic had a
publisher before the deadline), no required node gave up, and every node stopped cleanly.
"""

from __future__ import annotations

import json
import os
import signal
import sys
import tempfile
import time
from pathlib import Path
from typing import TextIO

import numpy as np
import yaml

from interfaces_py.runner import spin_for

from .evaluation import posterior_bound_figures
from .process import ManagedProcess, clean_fastdds_shm
from .system_file import NodeSpec, SystemSpec

# Keys of the posterior Cramér–Rao bound in a run report (per robot and, for the first, on top).
BOUND_KEYS = ('position_crlb_rmse_m', 'heading_crlb_rmse_rad', 'position_efficiency',
              'heading_efficiency', 'claimed_std_above_bound_fraction')


def child_environment(log_dir: str) -> dict[str, str]:
    """The environment of every node process: loopback-only DDS, our own log folder."""
    env = dict(os.environ)
    env['ROS_AUTOMATIC_DISCOVERY_RANGE'] = 'LOCALHOST'   # never send DDS traffic off the machine
    env.setdefault('ROS_DOMAIN_ID', '0')
    env['ROS_LOG_DIR'] = log_dir
    env['PYTHONUNBUFFERED'] = '1'
    env['RCUTILS_COLORIZED_OUTPUT'] = '0'
    return env


def fused_sensors(spec: SystemSpec, robot: str) -> tuple[bool, bool]:
    """(BeAMS, IR-LPS): whether the localization of ``robot`` fuses them — its ``use_beams`` /
    ``use_irlps`` (parameter files, then explicit parameters) and the scenario's ``sensors``."""
    from interfaces_py.scenario_binding import irlps_available

    ns = '/' + robot.strip('/') if robot.strip('/') else '/'
    use = {'use_beams': True, 'use_irlps': True}
    for node in spec.nodes:
        if node.executable != 'localization_node' or \
                ('/' + node.namespace.strip('/') if node.namespace.strip('/') else '/') != ns:
            continue
        for path in node.params_files:
            doc = yaml.safe_load(Path(path).read_text()) or {}
            for section in doc.values():
                params = (section or {}).get('ros__parameters', {}) if isinstance(section, dict) \
                    else {}
                use.update({k: bool(params[k]) for k in use if k in params})
        use.update({k: bool(node.parameters[k]) for k in use if k in node.parameters})
    sc = spec.scenario
    beams, irlps = use['use_beams'], use['use_irlps']
    if sc is not None:
        beams = beams and sc.sensors.get('beams', True)
        irlps = irlps and sc.sensors.get('irlps', True) and irlps_available(sc)
    return beams, irlps


def run_bound(spec: SystemSpec, monitor, robot: str, errors) -> tuple[dict, object, object]:
    """The posterior CRLB of ``robot``'s run from what ``monitor`` recorded, at the scored poses
    ``errors`` (``TrackEvaluator.errors()``): (figures of BOUND_KEYS, bound position std, heading
    std). Without a scenario (no odometry noise, no mounting): None figures."""
    sc = spec.scenario
    if sc is None:
        nan = np.full(len(errors), np.nan)
        return dict.fromkeys(BOUND_KEYS), nan, nan
    rb = sc.robot(robot)
    beams, irlps = fused_sensors(spec, robot)
    t, e = rb.turret_offset, rb.emitter_offset
    return posterior_bound_figures(
        monitor.tracks[robot].truth, errors, sc.noise['odometry'],
        bearings=monitor.bearing_log[robot] if beams else (), beacons=monitor.beacons,
        range_differences=monitor.dpoa_log[robot] if irlps else (),
        turret_offset=(t.x, t.y, 0.0), emitter_offset=(e.x, e.y, e.z))


def _finite(v: float) -> float | None:
    return float(v) if np.isfinite(v) else None


class Supervisor:
    def __init__(self, spec: SystemSpec, out: TextIO = sys.stdout, log_dir: str | None = None,
                 sigint_timeout_s: float = 5.0, sigterm_timeout_s: float = 3.0,
                 recorder: NodeSpec | None = None) -> None:
        self.spec = spec
        self.out = out
        self.log_dir = log_dir or tempfile.mkdtemp(prefix='beams-system-')
        self.sigint_timeout_s = sigint_timeout_s
        self.sigterm_timeout_s = sigterm_timeout_s
        self.stop_requested: str | None = None
        self.forced_kills = 0
        self.shm_cleanups = 0
        os.makedirs(self.log_dir, exist_ok=True)
        self.log_file = open(os.path.join(self.log_dir, 'system.log'), 'a', buffering=1)
        env = child_environment(self.log_dir)
        self.procs = [ManagedProcess(n, env, out, self.log_file, on_killed=self._killed)
                      for n in spec.nodes]
        # --record: the recorder is the first process started and the last one stopped, so the
        # recording holds the whole run, start-up and shutdown included.
        self.recorder = None
        if recorder is not None:
            self.recorder = ManagedProcess(recorder, env, out, self.log_file,
                                           on_killed=self._killed)
            self.procs.insert(0, self.recorder)

    def say(self, text: str) -> None:
        line = f'[beams-system] {text}\n'
        self.out.write(line)
        self.out.flush()
        self.log_file.write(line)

    def _killed(self) -> None:
        """A process died by SIGKILL: its FastDDS segments and ports stay in /dev/shm. They are
        cleaned when the run's processes have stopped, not now: the live nodes still have the
        dead one's ports mapped, and removing them under a live writer is the hazard FastDDS's
        own zombie-port handling guards against (a restarted node's participant reclaims its
        zombie ports itself)."""
        self.forced_kills += 1

    def _clean_shm_after_kills(self) -> None:
        if self.forced_kills:
            self.say(f'{self.forced_kills} process(es) ended by SIGKILL in this run: cleaning the '
                     f'FastDDS segments they left in /dev/shm')
            self.shm_cleanups += 1
            clean_fastdds_shm(self.out)

    def _on_signal(self, signum, frame):  # noqa: ARG002
        self.stop_requested = signal.Signals(signum).name

    def run(self, duration_s: float | None, report_path: str | None = None,
            plot_path: str | None = None) -> int:
        import rclpy
        from rclpy.context import Context
        from rclpy.signals import SignalHandlerOptions

        from interfaces_py.runner import make_executor

        from .monitor import SystemMonitor

        old = {s: signal.signal(s, self._on_signal) for s in (signal.SIGINT, signal.SIGTERM)}
        os.environ['ROS_AUTOMATIC_DISCOVERY_RANGE'] = 'LOCALHOST'
        os.environ.setdefault('ROS_LOG_DIR', self.log_dir)
        context = Context()
        rclpy.init(context=context, signal_handler_options=SignalHandlerOptions.NO)
        executor = make_executor(context)
        robots = tuple(self.spec.robots) or ('/',)
        monitor = SystemMonitor(robots=robots, context=context)
        executor.add_node(monitor)
        t_start = time.monotonic()
        up = False
        startup_s = None
        run_s = 0.0
        problems: list[str] = []
        try:
            self.say(f'system {self.spec.name!r} from {self.spec.path}: '
                     f'{len(self.procs)} node process(es), ROS_DOMAIN_ID='
                     f'{os.environ.get("ROS_DOMAIN_ID", "0")}, logs in {self.log_dir}')
            for name, why in self.spec.skipped:
                self.say(f'not starting {name}: {why}')
            if self.spec.nodes and all(n.parameters.get('use_sim_time') is True
                                       for n in self.spec.nodes):
                self.say('use_sim_time: every node\'s clock follows /clock (beams-bag play); '
                         'their timers stand still until it arrives')
            for p in self.procs:
                p.start()
                self.say(f'started {p.spec.fqn} (pid {p.pid}): {" ".join(p.spec.argv()[1:])}')
                if p is self.recorder and not self._wait_for_recorder(executor, monitor, t_start):
                    problems.append('the recorder did not start')
                    self.say(problems[-1])
                    break
            deadline = t_start + self.spec.startup_timeout_s
            missing = list(self.spec.expect_topics)
            while not self.stop_requested and not problems:
                spin_for(executor, 0.05)
                self._supervise(False)
                missing = monitor.missing_publishers(self.spec.expect_topics)
                if not missing:
                    up = True
                    break
                if self._required_gave_up():
                    break
                if time.monotonic() > deadline:
                    break
            if up:
                startup_s = time.monotonic() - t_start
                self.say(f'system up in {startup_s:.2f} s (all expected topics have publishers)')
                t_up = time.monotonic()
                last_note = t_up
                while not self.stop_requested:
                    spin_for(executor, 0.05)
                    self._supervise(False)
                    now = time.monotonic()
                    if duration_s is not None and now - t_up >= duration_s:
                        break
                    if self._required_gave_up():
                        problems.append('a required node exhausted its restarts')
                        break
                    if now - last_note >= 10.0:
                        last_note = now
                        self.say(f'running {now - t_up:.0f} s')
                run_s = time.monotonic() - t_up
            elif not self.stop_requested and not problems:
                why = (f'expected topics without a publisher after '
                       f'{self.spec.startup_timeout_s} s: {", ".join(missing)}'
                       if not self._required_gave_up() else 'a required node failed at start')
                problems.append(f'system did not come up: {why}')
                self.say(problems[-1])
            if self.stop_requested:
                self.say(f'received {self.stop_requested}: stopping')
            topics_seen = monitor.topics_seen()
        finally:
            for s, h in old.items():
                signal.signal(s, signal.SIG_IGN)
            self._stop_all()
            self._clean_shm_after_kills()
            for s, h in old.items():
                signal.signal(s, h)
        for p in self.procs:
            r = p.record
            # -SIGINT after our SIGINT: a program that had no handler for it yet (a node in its
            # first ~50 ms, before its executable installed one) or never has one (a plain
            # driver) ended as it was asked to.
            asked = r.stopped_by_us and r.exit_code == -signal.SIGINT
            if r.exit_code not in (0, None) and not asked:
                if p.spec.required or r.gave_up:
                    problems.append(f'{r.name} exited with code {r.exit_code}')
        recording = self._recording_summary(problems)
        report = self._report(monitor, up, startup_s, run_s, topics_seen, problems)
        if recording is not None:
            report['recording'] = recording
        executor.shutdown()        # first: the events executor holds the monitor's entities
        monitor.destroy_node()
        rclpy.try_shutdown(context=context)
        self._print_summary(report)
        if report_path:
            Path(report_path).parent.mkdir(parents=True, exist_ok=True)
            Path(report_path).write_text(json.dumps(report, indent=2, sort_keys=False) + '\n')
            self.say(f'report written to {report_path}')
        if plot_path:
            from .plot import plot_run
            plot_run(report, plot_path)
            self.say(f'plot written to {plot_path}')
        self.log_file.close()
        ok = up and not problems and self.stop_requested in (None, 'SIGINT', 'SIGTERM')
        return 0 if ok else 1

    def _wait_for_recorder(self, executor, monitor, t_start: float) -> bool:
        """Spin until the recorder's node is in the graph (it then discovers every topic as it
        appears), or it died, or the start-up deadline passed."""
        name = self.recorder.spec.name
        while time.monotonic() < t_start + self.spec.startup_timeout_s and \
                not self.stop_requested:
            spin_for(executor, 0.05)
            if not self.recorder.running:
                return False
            if any(n == name for n, _ in monitor.get_node_names_and_namespaces()):
                self.say(f'recording into {self._recording_path()}')
                return True
        return False

    def _recording_path(self) -> str:
        command = self.recorder.spec.command
        return command[command.index('record') + 1]

    def _recording_summary(self, problems: list[str]) -> dict | None:
        """The report's ``recording`` section, read back from the finished recording."""
        if self.recorder is None:
            return None
        from interfaces_py.errors import ConfigError

        from .recording import recording_info

        path = self._recording_path()
        try:
            return recording_info(path).as_dict()
        except ConfigError as exc:
            problems.append(f'recording {path} unreadable: {exc}')
            return {'path': path, 'error': str(exc)}

    def _supervise(self, stopping: bool) -> None:
        for p in self.procs:
            p.supervise(stopping)

    def _required_gave_up(self) -> bool:
        return any(p.record.gave_up and p.spec.required for p in self.procs)

    def _stop_all(self) -> None:
        """Stop every node at once (each takes ~0.2 s to shut down: one after the other that was
        ~2 s per run), then the recorder, so that it has every message the nodes sent."""
        from concurrent.futures import ThreadPoolExecutor

        nodes = [p for p in reversed(self.procs) if p is not self.recorder]
        with ThreadPoolExecutor(max_workers=max(len(nodes), 1)) as pool:
            codes = list(pool.map(lambda p: p.stop(self.sigint_timeout_s,
                                                   self.sigterm_timeout_s), nodes))
        if self.recorder is not None and self.recorder in self.procs:
            nodes.append(self.recorder)
            codes.append(self.recorder.stop(self.sigint_timeout_s, self.sigterm_timeout_s))
        for p, code in zip(nodes, codes):
            if code is not None:
                self.say(f'stopped {p.spec.fqn}: exit code {code}')

    def _report(self, monitor, up: bool, startup_s, run_s: float, topics_seen: dict,
                problems: list[str]) -> dict:
        per_robot = {}
        for robot in monitor.robots:
            s = monitor.tracks[robot].summary(run_s)
            for kind, track in monitor.fix_tracks[robot].items():
                fs = track.summary(run_s)
                s[f'{kind}_fix'] = {'count': fs['poses_received'],
                                    'position_rmse_m': fs.get('position_rmse_m'),
                                    'position_max_error_m': fs.get('position_max_error_m')}
                if kind == 'triangulated':
                    s[f'{kind}_fix']['heading_rmse_rad'] = fs.get('heading_rmse_rad')
            s['bearings_received'] = monitor.bearings_received[robot]
            s['bearing_messages'] = monitor.bearing_messages[robot]
            s['dpoa_received'] = monitor.dpoa_received[robot]
            s['truth_path'] = [list(map(float, p)) for p in monitor.truth_path[robot][::5]]
            s['estimate_path'] = [list(map(float, p)) for p in monitor.estimate_path[robot][::2]]
            errs = monitor.tracks[robot].errors()
            try:
                bound, b_pos, b_head = run_bound(self.spec, monitor, robot, errs)
            except (ValueError, ArithmeticError, np.linalg.LinAlgError) as exc:
                # The report is never lost for a figure that could not be computed.
                self.say(f'{robot}: posterior bound not computed: {exc}')
                nan = np.full(len(errs), np.nan)
                bound, b_pos, b_head = dict.fromkeys(BOUND_KEYS), nan, nan
            s.update(bound)
            # t, position error, heading error, and the bound's std there (None: no bound)
            s['error_series'] = [[float(e[0]), float((e[1] ** 2 + e[2] ** 2) ** 0.5),
                                  float(e[3]), _finite(bp), _finite(bh)]
                                 for e, bp, bh in zip(errs[::2], b_pos[::2], b_head[::2])]
            per_robot[robot] = s
        first = per_robot[monitor.robots[0]]
        report = {
            'system': self.spec.name,
            'system_file': str(self.spec.path),
            'ok': up and not problems,
            'problems': problems,
            'startup_s': startup_s,
            'duration_s': run_s,
            'stop_reason': self.stop_requested or ('duration' if up else 'startup failed'),
        }
        for key in ('position_rmse_m', 'heading_rmse_rad', 'position_max_error_m',
                    'pose_rate_hz', 'seconds_without_pose', 'bearings_received',
                    'dpoa_received', 'within_3sigma_fraction', 'triangulated_fix', 'irlps_fix',
                    *BOUND_KEYS):
            report[key] = first.get(key)
        report['robots'] = {r: {k: v for k, v in s.items()
                                if k not in ('truth_path', 'estimate_path', 'error_series')}
                            for r, s in per_robot.items()}
        report['nodes'] = {p.record.name: {'restarts': p.record.restarts,
                                           'exit_code': p.record.exit_code,
                                           'exit_codes': p.record.exit_codes,
                                           'gave_up': p.record.gave_up,
                                           'downtime_s': round(p.record.downtime_s, 3)}
                           for p in self.procs}
        report['forced_kills'] = self.forced_kills
        report['fastdds_shm_cleanups'] = self.shm_cleanups
        report['topics_seen'] = topics_seen
        report['beacons'] = {str(k): v for k, v in sorted(monitor.beacons.items())}
        report['receivers'] = {str(k): v for k, v in sorted(monitor.receivers.items())}
        cov = monitor.coverage_extent()
        report['coverage'] = None if cov is None else {
            'extent': cov[:4], 'width': cov[5], 'height': cov[6], 'data': cov[4]}
        report['tracks'] = {r: {k: per_robot[r][k] for k in ('truth_path', 'estimate_path',
                                                              'error_series')}
                            for r in per_robot}
        if self.spec.scenario is not None:
            sc = self.spec.scenario
            report['scenario'] = {'name': sc.name, 'file': str(sc.path), 'table': sc.table,
                                  'sensors': sc.sensors}
        return report

    def _print_summary(self, report: dict) -> None:
        self.say('summary:')

        def fmt(v, scale=1.0, unit=''):
            return 'n/a' if v is None else f'{v * scale:.4g}{unit}'
        for robot, s in report['robots'].items():
            self.say(f'  robot {robot}: position RMSE {fmt(s.get("position_rmse_m"), 100, " cm")}'
                     f', max {fmt(s.get("position_max_error_m"), 100, " cm")}, heading RMSE '
                     f'{fmt(s.get("heading_rmse_rad"), 57.29577951308232, " deg")}, pose rate '
                     f'{fmt(s.get("pose_rate_hz"), 1, " Hz")}, bearings '
                     f'{s.get("bearings_received")}, dpoa {s.get("dpoa_received")}')
            if s.get('position_crlb_rmse_m') is not None:
                self.say(f'    posterior CRLB {fmt(s["position_crlb_rmse_m"], 100, " cm")}, '
                         f'{fmt(s["heading_crlb_rmse_rad"], 57.29577951308232, " deg")}: '
                         f'efficiency (RMSE / bound) {fmt(s["position_efficiency"])} position, '
                         f'{fmt(s["heading_efficiency"])} heading')
            for kind in ('triangulated_fix', 'irlps_fix'):
                f = s.get(kind) or {}
                self.say(f'    {kind.replace("_", " ")}es alone: {f.get("count", 0)}, position '
                         f'RMSE {fmt(f.get("position_rmse_m"), 100, " cm")}')
        for name, n in report['nodes'].items():
            self.say(f'  node {name}: exit {n["exit_code"]}, restarts {n["restarts"]}')
        self.say(f'  duration {report["duration_s"]:.1f} s, ok={report["ok"]}'
                 + (f', problems: {"; ".join(report["problems"])}' if report['problems'] else ''))
