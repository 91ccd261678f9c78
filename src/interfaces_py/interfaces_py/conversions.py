"""Conversions between standard messages and the plain records the cores use.

Angles follow REP-103 (radians, counter-clockwise). Only planar poses are needed: the robot moves on
the floor, so a pose is (x, y, yaw) and an orientation is a rotation about z.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from .checks import MAX_COORDINATE_M
from .errors import LayoutError


def yaw_to_quaternion(yaw: float) -> tuple[float, float, float, float]:
    """(x, y, z, w) of a rotation of ``yaw`` about z."""
    return (0.0, 0.0, math.sin(yaw / 2.0), math.cos(yaw / 2.0))


def quaternion_to_yaw(q) -> float:
    """Yaw of a quaternion message or (x, y, z, w) tuple (rotation about z; roll/pitch ignored)."""
    x, y, z, w = (q.x, q.y, q.z, q.w) if hasattr(q, 'w') else q
    return math.atan2(2.0 * (w * z + x * y), 1.0 - 2.0 * (y * y + z * z))


def stamp_to_seconds(stamp) -> float:
    """builtin_interfaces/Time -> float seconds."""
    return stamp.sec + stamp.nanosec * 1e-9


def stamp_parts(t: float) -> tuple[int, int]:
    """float seconds -> (sec, nanosec) of a builtin_interfaces/Time."""
    sec = math.floor(t)
    nanosec = int(round((t - sec) * 1e9))
    if nanosec >= 1_000_000_000:
        sec, nanosec = sec + 1, nanosec - 1_000_000_000
    return int(sec), nanosec


def seconds_to_stamp(t: float):
    """float seconds -> builtin_interfaces/Time."""
    from builtin_interfaces.msg import Time

    sec, nanosec = stamp_parts(t)
    return Time(sec=sec, nanosec=nanosec)


@dataclass(frozen=True)
class Pose2D:
    """A planar pose at an instant, with its 3x3 covariance over (x, y, yaw) when known."""

    t: float
    x: float
    y: float
    yaw: float
    cov: np.ndarray | None = None
    frame_id: str = ''


# Indices of x, y, yaw in a ROS 6x6 row-major covariance (x, y, z, roll, pitch, yaw).
_COV_INDEX = (0, 1, 5)


def cov6_to_cov3(cov36) -> np.ndarray:
    c = np.asarray(cov36, dtype=float).reshape(6, 6)
    return c[np.ix_(_COV_INDEX, _COV_INDEX)]


def cov3_to_cov6(cov3: np.ndarray, *, unused_variance: float = 1e6) -> list[float]:
    """3x3 (x, y, yaw) covariance -> 36 floats, with a large variance on z/roll/pitch
    (robot_localization's convention for dimensions a 2-D filter does not estimate)."""
    return cov3_to_cov6_array(cov3, unused_variance=unused_variance).tolist()


# Where the 3x3 (x, y, yaw) block and the z/roll/pitch diagonal sit in the flat 6x6.
_FLAT_XY_YAW = np.array([6 * r + c for r in _COV_INDEX for c in _COV_INDEX])
_FLAT_UNUSED = np.array([14, 21, 28])


def cov3_to_cov6_array(cov3: np.ndarray, *, unused_variance: float = 1e6) -> np.ndarray:
    """:func:`cov3_to_cov6` as a float64 array of 36 (what a serialized message takes)."""
    c = np.zeros(36)
    c[_FLAT_UNUSED] = unused_variance
    c[_FLAT_XY_YAW] = np.asarray(cov3, dtype=float).reshape(-1)
    return c


def _finite_or_raise(where: str, **values: float) -> None:
    for name, v in values.items():
        if not math.isfinite(v):
            raise LayoutError(f'{where}: {name} is not finite ({v})', name)


def _planar_pose(where: str, pose) -> tuple[float, float, float]:
    """(x, y, yaw) of a geometry_msgs/Pose; LayoutError on NaN/Inf (field = the value's name), a
    position beyond ±MAX_COORDINATE_M ('pose.pose.position') or an orientation that is not a unit
    quaternion ('pose.pose.orientation'). The norm is taken with hypot: squaring a component of
    1e300 overflows (issue 15), hypot scales first."""
    p, q = pose.position, pose.orientation
    _finite_or_raise(where, x=p.x, y=p.y, qx=q.x, qy=q.y, qz=q.z, qw=q.w)
    if not (abs(p.x) <= MAX_COORDINATE_M and abs(p.y) <= MAX_COORDINATE_M):
        raise LayoutError(f'{where}: position ({p.x:g}, {p.y:g}) beyond ±{MAX_COORDINATE_M:g} m',
                          'pose.pose.position')
    norm = math.hypot(q.x, q.y, q.z, q.w)
    if abs(norm - 1.0) > 1e-3:
        raise LayoutError(f'{where}: orientation quaternion has norm {norm:.6g}, expected 1',
                          'pose.pose.orientation')
    # normalised before use: within 1e-3 of unit, the yaw formula assumes a unit quaternion
    return p.x, p.y, quaternion_to_yaw((q.x / norm, q.y / norm, q.z / norm, q.w / norm))


def odometry_to_pose2d(msg) -> Pose2D:
    """nav_msgs/Odometry -> Pose2D (LayoutError on NaN/Inf, an out-of-range position or a
    non-unit quaternion; the covariance is passed on unchecked, see checks.covariance_problem)."""
    x, y, yaw = _planar_pose('odometry', msg.pose.pose)
    return Pose2D(stamp_to_seconds(msg.header.stamp), x, y, yaw,
                  cov6_to_cov3(msg.pose.covariance), msg.header.frame_id)


def pose_with_covariance_to_pose2d(msg) -> Pose2D:
    """geometry_msgs/PoseWithCovarianceStamped -> Pose2D (LayoutError as odometry_to_pose2d, and
    on a non-finite covariance)."""
    x, y, yaw = _planar_pose('pose', msg.pose.pose)
    cov = cov6_to_cov3(msg.pose.covariance)
    if not np.all(np.isfinite(cov)):
        raise LayoutError('pose: covariance is not finite', 'pose.covariance')
    return Pose2D(stamp_to_seconds(msg.header.stamp), x, y, yaw, cov, msg.header.frame_id)


def fill_pose(pose_msg, x: float, y: float, yaw: float) -> None:
    """Write a planar pose into a geometry_msgs/Pose."""
    pose_msg.position.x, pose_msg.position.y, pose_msg.position.z = float(x), float(y), 0.0
    qx, qy, qz, qw = yaw_to_quaternion(float(yaw))
    o = pose_msg.orientation
    o.x, o.y, o.z, o.w = qx, qy, qz, qw


def pose_with_covariance_msg(t: float, frame_id: str, x: float, y: float, yaw: float,
                             cov3: np.ndarray):
    """Build a geometry_msgs/PoseWithCovarianceStamped."""
    from geometry_msgs.msg import PoseWithCovarianceStamped

    msg = PoseWithCovarianceStamped()
    msg.header.stamp = seconds_to_stamp(t)
    msg.header.frame_id = frame_id
    fill_pose(msg.pose.pose, x, y, yaw)
    msg.pose.covariance = cov3_to_cov6(cov3)
    return msg


def pose_with_covariance_bytes(t: float, frame_id: str, x: float, y: float, yaw: float,
                               cov3: np.ndarray) -> bytes:
    """The message of :func:`pose_with_covariance_msg`, serialized (``interfaces_py.wire``): what
    a publisher's ``publish`` takes, for a node that publishes it at sensor rate (built and
    serialized in ~10 µs; rclpy's object and its conversion in publish cost ~100 µs more)."""
    from .wire import encode, header, message_classes

    c = message_classes()
    return encode(c['geometry_msgs/msg/PoseWithCovarianceStamped'](
        header=header(*stamp_parts(t), frame_id),
        pose=c['geometry_msgs/msg/PoseWithCovariance'](pose=_wire_pose(c, x, y, yaw),
                                                       covariance=cov3_to_cov6_array(cov3))))


def _wire_pose(c: dict, x: float, y: float, yaw: float):
    """The geometry_msgs/Pose of :func:`fill_pose`, from the wire message classes ``c``."""
    qx, qy, qz, qw = yaw_to_quaternion(float(yaw))
    return c['geometry_msgs/msg/Pose'](
        position=c['geometry_msgs/msg/Point'](x=float(x), y=float(y), z=0.0),
        orientation=c['geometry_msgs/msg/Quaternion'](x=qx, y=qy, z=qz, w=qw))


def odometry_bytes(stamp, frame_id: str, child_frame_id: str, x: float, y: float, yaw: float,
                   v: float = 0.0, w: float = 0.0,
                   twist_covariance: np.ndarray | None = None) -> bytes:
    """A serialized nav_msgs/Odometry (``interfaces_py.wire``) of a planar pose and its body twist
    (v [m/s] forward, w [rad/s] about z), for a node publishing it at sensor rate. ``stamp``:
    anything with ``sec`` and ``nanosec``; pose covariance zero, ``twist_covariance`` 36 floats
    or zero."""
    from .wire import encode, header, message_classes

    c = message_classes()
    vec = c['geometry_msgs/msg/Vector3']
    twist_cov = np.zeros(36) if twist_covariance is None \
        else np.asarray(twist_covariance, dtype=np.float64)
    return encode(c['nav_msgs/msg/Odometry'](
        header=header(stamp.sec, stamp.nanosec, frame_id),
        child_frame_id=child_frame_id,
        pose=c['geometry_msgs/msg/PoseWithCovariance'](pose=_wire_pose(c, x, y, yaw),
                                                       covariance=np.zeros(36)),
        twist=c['geometry_msgs/msg/TwistWithCovariance'](
            twist=c['geometry_msgs/msg/Twist'](linear=vec(x=float(v), y=0.0, z=0.0),
                                               angular=vec(x=0.0, y=0.0, z=float(w))),
            covariance=twist_cov)))
