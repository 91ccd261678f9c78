"""Receivers node: a basic locating cell of IR-LPS ceiling receivers, simulated from the true pose.

Subscribes ``ground_truth/odom`` (nav_msgs/Odometry, reliable) and publishes, at ``rate_hz`` and
only when a new pose arrived, one ``irlps/dpoa`` batch (PointCloud2, layout ``layouts.DPOA``): one
record per receiver pair (i vs main) with the noisy DPOA drawn from eq. (14) at the emitter's
position, the range difference, SNR_eff and the variances. Only receivers above the SNR threshold
appear; the main receiver is the best signal. The CI grid is published once on ``/irlps/coverage``
(OccupancyGrid, latched, cell value = CI, -1 = excluded wall band) and the receivers/coverage as
markers on ``/markers``; ``/diagnostics`` reports the CI at the robot, the main receiver, the rate
and the malformed inputs dropped. All physics lives in the pure modules (``cell``, ``coverage``).
"""

from __future__ import annotations

import math
import time
from collections import deque

import numpy as np
from diagnostic_msgs.msg import DiagnosticArray
from geometry_msgs.msg import Point
from nav_msgs.msg import OccupancyGrid, Odometry
from rclpy.node import Node
from sensor_msgs.msg import PointCloud2
from std_msgs.msg import ColorRGBA
from visualization_msgs.msg import Marker, MarkerArray

from interfaces_py import frames, layouts, qos, topics
from interfaces_py.conversions import odometry_to_pose2d
from interfaces_py.diagnostics import OK, WARN, DropCounter, make_array, make_status
from interfaces_py.errors import ConfigError, LayoutError
from interfaces_py.params import declare, reject_unknown
from interfaces_py.pointcloud import pack
from interfaces_py.runner import run_node

from .cell import ReceiverCell, square_cell
from .coverage import coverage_map
from .frontend import F4Lag
from .hardware import default_hardware_path, load_hardware

NODE_NAME = 'irlps_receivers'


class ReceiversNode(Node):
    """The IR-LPS cell: true pose in, DPOA batches, coverage grid, markers and diagnostics out."""

    def __init__(self, **kwargs) -> None:
        super().__init__(NODE_NAME, **kwargs)
        hw_file = declare(self, 'hardware_file', '', 'hardware YAML (units in key names); empty = '
                          'the package config/irlps_hardware.yaml')
        self.rate_hz = declare(self, 'rate_hz', 10.0, 'DPOA batch rate [Hz]', min_value=0.1,
                               max_value=1000.0)
        centre = declare(self, 'cell_center_m', [1.5, 1.0], 'cell centre x, y in map [m] (used '
                         'for the default receiver layout)')
        side = declare(self, 'cell_side_m', 3.0, 'separation of the corner receivers [m] (default '
                       'layout)', min_value=0.1, max_value=100.0)
        ceiling = declare(self, 'ceiling_height_m', 3.0, 'receiver height [m] (default layout)',
                          min_value=0.1, max_value=100.0)
        if len(centre) != 2:
            raise ConfigError(f'parameter {NODE_NAME}.cell_center_m: expected [x, y], got {centre}')
        default_positions = square_cell(centre, side, ceiling).ravel().tolist()
        flat = declare(self, 'receiver_positions_m', default_positions,
                       'receiver positions in map, flat [x1, y1, z1, x2, ...] [m]; default: four '
                       'corners then the centre of the cell')
        if len(flat) < 3 or len(flat) % 3:
            raise ConfigError(f'parameter {NODE_NAME}.receiver_positions_m: expected x, y, z '
                              f'triples, got {len(flat)} numbers')
        receivers = np.asarray(flat, dtype=float).reshape(-1, 3)
        if not np.all(np.isfinite(receivers)):
            raise ConfigError(f'parameter {NODE_NAME}.receiver_positions_m: must be finite')
        ids = declare(self, 'receiver_ids', list(range(1, receivers.shape[0] + 1)),
                      'receiver ids, one per receiver (default 1..N)', min_value=0,
                      max_value=2 ** 32 - 1)
        if len(ids) != receivers.shape[0] or len(set(ids)) != len(ids):
            raise ConfigError(f'parameter {NODE_NAME}.receiver_ids: expected {receivers.shape[0]} '
                              f'distinct ids, got {ids}')
        offset = declare(self, 'emitter_offset_m', [0.0, 0.0, 0.5],
                         'emitter position on base_link x, y, z [m] (Table I: 0.5 m high)')
        if len(offset) != 3:
            raise ConfigError(f'parameter {NODE_NAME}.emitter_offset_m: expected [x, y, z], got '
                              f'{offset}')
        seed = declare(self, 'seed', -1, 'noise seed (-1 = random)', min_value=-1)
        self.frame_id = declare(self, 'frame_id', frames.MAP, 'map frame of poses and receivers')
        self.pose_timeout_s = declare(self, 'pose_timeout_s', 1.0, 'no pose for this long = stale '
                                      '[s]', min_value=0.0)
        grid = declare(self, 'coverage_grid_m', 0.05, 'resolution of the published CI grid [m]',
                       min_value=0.001, max_value=10.0)
        margin = declare(self, 'coverage_margin_m', 0.0, 'CI grid extends beyond the receivers by '
                         'this much [m]', min_value=0.0)
        wall = declare(self, 'wall_margin_m', 0.0, 'band along the grid border excluded from '
                       'coverage (walls; paper: 0.7 m) [m]', min_value=0.0)
        self.apply_lag = declare(self, 'apply_f4_lag', True, 'lag the true ranges through the '
                                 'first-order F4 (Section V-B: movement error)')
        diag_period = declare(self, 'diagnostics_period_s', 1.0, 'diagnostics period [s]',
                              min_value=0.05)
        reject_unknown(self)

        path = hw_file or str(default_hardware_path())
        self.hw = load_hardware(path)
        self.hardware_path = path
        if np.any(receivers[:, 2] <= offset[2]):
            raise ConfigError(f'parameter {NODE_NAME}.emitter_offset_m: the emitter '
                              f'({offset[2]} m) must be below every receiver')
        self.cell = ReceiverCell(self.hw, receivers)
        self.receiver_ids = np.asarray(ids, dtype=np.uint32)
        self.offset = np.asarray(offset, dtype=float)
        self.rng = np.random.default_rng(None if seed < 0 else seed)
        self.metres_per_rad = self.hw.metres_per_radian

        self.drops = DropCounter()
        self._pose = None           # (stamp msg, t [s], emitter position (3,))
        self._pose_arrival = None   # monotonic time of the last accepted pose
        self._pose_used = True
        self.lag = F4Lag(self.hw.f4_cutoff_hz) if self.apply_lag else None
        self._last_state = None
        self._publish_times: deque[float] = deque()
        self.batches = 0

        self.pub_dpoa = self.create_publisher(PointCloud2, topics.DPOA, qos.SENSOR_PUB)
        self.pub_cov = self.create_publisher(OccupancyGrid, topics.COVERAGE, qos.LATCHED)
        self.pub_markers = self.create_publisher(MarkerArray, topics.MARKERS, qos.LATCHED)
        self.pub_diag = self.create_publisher(DiagnosticArray, topics.DIAGNOSTICS, qos.RELIABLE)
        self.create_subscription(Odometry, topics.GROUND_TRUTH, self._on_pose, qos.RELIABLE)

        lo, hi = receivers.min(axis=0), receivers.max(axis=0)
        self.coverage = coverage_map(self.hw, receivers, emitter_height_m=float(offset[2]),
                                     grid_m=grid, wall_margin_m=wall,
                                     region=(lo[0] - margin, hi[0] + margin,
                                             lo[1] - margin, hi[1] + margin))
        self._publish_coverage()
        self.create_timer(1.0 / self.rate_hz, self._on_timer)
        self.create_timer(diag_period, self._on_diagnostics)
        self.get_logger().info(
            f'{receivers.shape[0]} receivers, hardware {path}, threshold '
            f'{self.hw.snr_threshold_db:g} dB, CI areas '
            + ', '.join(f'{k}: {a:.2f} m2' for k, a in self.coverage.area_by_ci_m2().items()))

    # ---- input ----
    def _on_pose(self, msg: Odometry) -> None:
        if msg.header.frame_id not in ('', self.frame_id):
            self.drops.count('wrong_frame')
            return
        try:
            pose = odometry_to_pose2d(msg)
        except LayoutError as exc:
            self.drops.count('bad_orientation' if exc.field == 'pose.pose.orientation'
                             else 'nonfinite_pose')
            return
        z = msg.pose.pose.position.z
        if not math.isfinite(z):
            self.drops.count('nonfinite_pose')
            return
        if self._pose is not None and pose.t < self._pose[1]:
            self.drops.count('stamp_backwards')
            return
        c, s = math.cos(pose.yaw), math.sin(pose.yaw)
        ox, oy, oz = self.offset
        emitter = np.array([pose.x + c * ox - s * oy, pose.y + s * ox + c * oy, z + oz])
        self._pose = (msg.header.stamp, pose.t, emitter)
        self._pose_arrival = time.monotonic()
        self._pose_used = False

    # ---- output ----
    def _on_timer(self) -> None:
        if self._pose is None or self._pose_used:
            return
        stamp, t, emitter = self._pose
        self._pose_used = True
        state = self.cell.evaluate(emitter)
        self._last_state = state
        truth = None
        if self.lag is not None:   # the F4 lag of a moving robot (Section V-B)
            lagged = self.lag.update(t, state.ranges_m[0])
            main = state.main_index[0]
            if main >= 0:
                truth = (lagged - lagged[main])[None, :]
        pairs = np.flatnonzero(state.pair_mask[0])
        if pairs.size == 0:
            return
        est = self.cell.draw_dpoa(state, self.rng, truth)[0]
        main = state.main_index[0]
        rec = layouts.DPOA.empty(pairs.size)
        pos = self.cell.receivers
        rec['x'], rec['y'], rec['z'] = pos[pairs, 0], pos[pairs, 1], pos[pairs, 2]
        rec['receiver_id'] = self.receiver_ids[pairs]
        rec['reference_id'] = self.receiver_ids[main]
        rec['ref_x'], rec['ref_y'], rec['ref_z'] = pos[main]
        rec['dpoa'] = est[pairs]
        rec['range_difference'] = est[pairs] * self.metres_per_rad
        rec['snr_eff_db'] = state.snr_eff_db[0, pairs]
        rec['variance'] = state.range_difference_var_m2[0, pairs]
        rec['reference_variance'] = state.reference_var_m2[0]
        rec['time'] = 0.0
        self.pub_dpoa.publish(pack(layouts.DPOA, rec, stamp=stamp, frame_id=self.frame_id))
        self.batches += 1
        self._publish_times.append(time.monotonic())
        self._prune_publish_times()

    def _prune_publish_times(self, window_s: float = 5.0) -> None:
        now = time.monotonic()
        while self._publish_times and now - self._publish_times[0] > window_s:
            self._publish_times.popleft()

    def _publish_coverage(self) -> None:
        cov = self.coverage
        now = self.get_clock().now().to_msg()
        grid = OccupancyGrid()
        grid.header.stamp = now
        grid.header.frame_id = self.frame_id
        grid.info.map_load_time = now
        grid.info.resolution = float(cov.resolution_m)
        grid.info.height, grid.info.width = (int(v) for v in cov.shape)
        grid.info.origin.position.x, grid.info.origin.position.y = map(float, cov.origin_xy)
        grid.info.origin.orientation.w = 1.0
        grid.data = cov.ci.astype(np.int8).ravel().tolist()   # row-major, x fastest (REP: map)
        self.pub_cov.publish(grid)
        self.pub_markers.publish(self._markers(now))

    def _markers(self, stamp) -> MarkerArray:
        out = MarkerArray()
        n = self.cell.n
        for k, (p, rid) in enumerate(zip(self.cell.receivers, self.receiver_ids)):
            for kind, mid in ((Marker.SPHERE, 2 * k), (Marker.TEXT_VIEW_FACING, 2 * k + 1)):
                m = Marker()
                m.header.stamp, m.header.frame_id = stamp, self.frame_id
                m.ns, m.id, m.type, m.action = 'irlps_receivers', mid, kind, Marker.ADD
                m.pose.position.x, m.pose.position.y = float(p[0]), float(p[1])
                m.pose.position.z = float(p[2]) + (0.15 if kind == Marker.TEXT_VIEW_FACING else 0)
                m.pose.orientation.w = 1.0
                m.scale.x = m.scale.y = m.scale.z = 0.1
                m.color.r, m.color.g, m.color.b, m.color.a = 1.0, 0.2, 0.2, 1.0
                if kind == Marker.TEXT_VIEW_FACING:
                    m.text = f'RP{int(rid)}'
                    m.color.r = m.color.g = m.color.b = 1.0
                out.markers.append(m)
        cov = self.coverage
        xs, ys = cov.centres()
        gx, gy = np.meshgrid(xs, ys)
        keep = cov.ci > 0
        m = Marker()
        m.header.stamp, m.header.frame_id = stamp, self.frame_id
        m.ns, m.id, m.type, m.action = 'irlps_coverage', 0, Marker.CUBE_LIST, Marker.ADD
        m.pose.orientation.w = 1.0
        m.scale.x = m.scale.y = float(cov.resolution_m)
        m.scale.z = 0.002
        for x, y, ci in zip(gx[keep], gy[keep], cov.ci[keep]):
            m.points.append(Point(x=float(x), y=float(y), z=0.001))
            f = float(ci) / n
            m.colors.append(ColorRGBA(r=1.0 - f, g=f, b=0.3, a=0.35))
        out.markers.append(m)
        return out

    def _on_diagnostics(self) -> None:
        values: dict = {'hardware_file': self.hardware_path,
                        'snr_threshold_db': self.hw.snr_threshold_db,
                        'batches_published': self.batches}
        self._prune_publish_times()
        times = self._publish_times
        rate = (len(times) - 1) / (times[-1] - times[0]) if len(times) > 1 \
            and times[-1] > times[0] else 0.0
        values['publish_rate_hz'] = rate
        level, message = OK, 'ok'
        state = self._last_state
        if state is None:
            level, message = WARN, 'no pose received yet'
        else:
            ci = int(state.coverage_index[0])
            main = int(state.main_index[0])
            values['ci_at_robot'] = ci
            values['main_receiver_id'] = int(self.receiver_ids[main]) if main >= 0 else -1
            values['pairs'] = int(state.pair_mask[0].sum())
            for rid, snr in zip(self.receiver_ids, state.snr_eff_db[0]):
                values[f'snr_eff_db.RP{int(rid)}'] = float(snr)
            if ci < 3:
                level, message = WARN, f'CI {ci} at the robot: fewer than 3 receivers above ' \
                                       f'threshold (no 2-D fix)'
            else:
                message = f'CI {ci} at the robot'
        if self._pose_arrival is not None:
            age = time.monotonic() - self._pose_arrival
            values['pose_age_s'] = age
            if age > self.pose_timeout_s:
                level, message = WARN, f'no pose for {age:.1f} s (stale)'
        values.update(self.drops.as_values())
        status = make_status(f'{NODE_NAME}: cell', level, message, values,
                             hardware_id='irlps_cell')
        self.pub_diag.publish(make_array(self.get_clock().now().to_msg(), [status]))


def main(args=None) -> None:
    run_node(ReceiversNode, args)


if __name__ == '__main__':  # pragma: no cover
    main()
