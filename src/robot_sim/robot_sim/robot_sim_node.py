"""robot_sim node: publishes the simulated robot's ground truth and its noisy wheel odometry.

Topics (relative, so a namespace applies):
- ``ground_truth/odom`` nav_msgs/Odometry in ``map`` -- evaluation and the sensor simulators only
- ``odom`` nav_msgs/Odometry ``odom`` -> ``base_link`` with twist -- what a real base driver gives
- ``ground_truth/teleport`` geometry_msgs/PoseWithCovarianceStamped in ``map`` -- moves the true
  robot (kidnapping tests); odometry does not see it, as on a real robot. A request the input
  gate refuses (``interfaces_py.input_gate``: a pose that does not convert -- NaN/Inf, beyond
  range, not a unit quaternion, a non-finite covariance -- or in another frame) is dropped and
  counted; its stamp is not checked (a request is acted on when it arrives)
- ``/diagnostics``: ticks published and the dropped teleport requests by reason
  (``teleport.dropped.<reason>``)
"""

from __future__ import annotations

import numpy as np
from diagnostic_msgs.msg import DiagnosticArray
from geometry_msgs.msg import PoseWithCovarianceStamped
from nav_msgs.msg import Odometry

from interfaces_py import frames, qos, topics
from interfaces_py.containment import ContainedNode
from interfaces_py.conversions import odometry_bytes, pose_with_covariance_to_pose2d
from interfaces_py.diagnostics import OK, make_array, make_status
from interfaces_py.drop_log import DropLog
from interfaces_py.errors import ConfigError
from interfaces_py.input_gate import DropLedger, InputGate
from interfaces_py.params import declare_schema
from interfaces_py.runner import run_node
from interfaces_py.scenario import load_scenario_param

from .drive import WheelOdometryErrors, SimulatedBase
from .parameters import ROBOT_SIM, base_settings

TELEPORT = 'ground_truth/teleport'


class RobotSimNode(ContainedNode):
    DIAGNOSTICS_PERIOD_S = 1.0

    def __init__(self, **kwargs) -> None:
        super().__init__('robot_sim', **kwargs)
        values = declare_schema(self, ROBOT_SIM)          # the one table (parameters.py)
        settings = base_settings(values)
        scenario_file = values['scenario_file']
        self.rate_hz = settings.rate_hz
        self.odom_enabled = settings.publish_odom
        if not scenario_file:
            raise ConfigError(f'parameter {self.get_fully_qualified_name()}.scenario_file: '
                              f'required (the trajectory and noise come from the scenario)')
        sc = load_scenario_param(self, scenario_file)
        robot = sc.robot(self.get_namespace())
        t = robot.trajectory
        x0, y0, yaw0 = robot.initial_pose
        self.base = SimulatedBase(t.waypoints, t.speed_mps, t.loop, t.max_yaw_rate_rps,
                                  robot.initial_pose, WheelOdometryErrors(**sc.noise['odometry']),
                                  np.random.default_rng(settings.seed))
        self.gate = InputGate('teleport', frames=(frames.MAP,))   # the true pose lives in map
        self.drops = DropLedger(('teleport',))
        self.drop_log = DropLog(self, self.drops)
        self.truth_pub = self.create_publisher(Odometry, topics.GROUND_TRUTH, qos.RELIABLE)
        self.odom_pub = self.create_publisher(Odometry, topics.ODOM, qos.SENSOR_PUB)
        self.create_subscription(PoseWithCovarianceStamped, TELEPORT, self._teleport,
                                 qos.RELIABLE)
        self.dt = settings.step_s
        self.last = self.get_clock().now()
        self.timer = self.create_timer(self.dt, self._tick)
        self.ticks = 0
        self.diag_pub = self.create_publisher(DiagnosticArray, topics.DIAGNOSTICS, qos.RELIABLE)
        self.create_timer(self.DIAGNOSTICS_PERIOD_S, self._publish_diagnostics)
        self.get_logger().info(f'scenario {sc.name!r}: {len(t.waypoints)} waypoints at '
                               f'{t.speed_mps} m/s, start ({x0:.2f}, {y0:.2f}, {yaw0:.2f})')

    def _teleport(self, msg: PoseWithCovarianceStamped) -> None:
        passed = self.drop_log.admit('teleport', self.gate.pose(
            msg, self.get_clock().now().nanoseconds * 1e-9, pose_with_covariance_to_pose2d))
        if passed is None:
            return
        p = passed.value
        self.get_logger().warn(f'teleported to ({p.x:.2f}, {p.y:.2f}, {p.yaw:.2f})')
        self.base.teleport(p.x, p.y, p.yaw)

    def _tick(self) -> None:
        now = self.get_clock().now()
        dt = (now - self.last).nanoseconds * 1e-9
        self.last = now
        if dt <= 0.0 or dt > 1.0:      # first tick or a stalled process: do not jump
            dt = self.dt
        v, w = self.base.step(dt)
        st = self.base.state
        stamp = now.to_msg()
        self.ticks += 1
        self.truth_pub.publish(self._odometry_msg(stamp, frames.MAP, st.x, st.y, st.yaw, v, w,
                                                  None))
        if self.odom_enabled:
            o = self.base.odometry
            self.odom_pub.publish(self._odometry_msg(stamp, frames.ODOM, o.x, o.y, o.yaw,
                                                     o.last_ds / dt, o.last_dyaw / dt, dt))

    def _odometry_msg(self, stamp, frame_id: str, x: float, y: float, yaw: float, v: float,
                      w: float, dt: float | None) -> bytes:
        """The serialized Odometry (``conversions.odometry_bytes``); with ``dt``, the twist
        covariance of the wheel-odometry noise over that tick."""
        cov = None
        if dt is not None:
            n = self.base.odometry.noise
            var_v = (n.linear_std_per_m ** 2) * abs(v) / dt + 1e-8
            var_w = (n.angular_std_per_rad ** 2 * abs(w) + n.angular_std_per_m ** 2 * abs(v)) \
                / dt + 1e-8
            cov = np.zeros(36)
            cov[0], cov[35] = var_v, var_w
            cov[[7, 14, 21, 28]] = 1e6
        return odometry_bytes(stamp, frame_id, frames.BASE_LINK, x, y, yaw, v, w, cov)


    def _publish_diagnostics(self) -> None:
        values = {'ticks': self.ticks, 'publish_odom': self.odom_enabled,
                  **self.drops.as_values()}
        level, message = self.callback_guard.report(OK, f'simulating at {self.rate_hz:g} Hz',
                                                    values)
        self.diag_pub.publish(make_array(self.get_clock().now().to_msg(), [make_status(
            f'{self.get_name()}: robot base', level, message, values, hardware_id='robot_sim')]))


def main(args=None) -> None:
    run_node(RobotSimNode, args)


if __name__ == '__main__':
    main()
