"""The drive gateway's ``ros2`` backend: a ROS 2 robot driven over DDS. One robot per
gateway (the first of HIMM_ROBOTS).

The robot's nav_msgs/Odometry (``ros_odom_topic``) goes onto the bus as himm
:class:`Odometry` (pose in ``odom``; speed the twist's forward speed, yaw rate its z).
Drive commands from the bus go through the same :class:`CommandLimiter` as every backend
(speed cap, acceleration and braking limits, the 300 ms watchdog), and every 20 ms the
result goes out as a geometry_msgs/Twist on ``ros_cmd_vel_topic``: forward speed and a
yaw rate steering toward the commanded heading (:func:`himm.drive.twist.twist_toward`).
When commands stop, the watchdog's step sends a *zero* Twist (the robot's own base
controller brakes within its limits) and keeps sending it until commands come back.
Once a pose has come, a himm :class:`RobotState` (the last pose, command and watchdog)
goes out at ``state_hz``.
"""

from __future__ import annotations

import math
import time

from himm.drive.limits import CommandLimiter, DriveLimits
from himm.drive.twist import TwistLimits, twist_toward
from himm.export.ros import quaternion_yaw, time_ns
from himm.wire import keys
from himm.wire.messages import Odometry, RobotState
from himm_services.drive_gateway.commands import StateReporter, report_trips, take_commands
from himm_services.drive_gateway.service import DriveSettings
from himm_services.ros2 import qos
from himm_services.ros2.convert import RosTypes
from himm_services.ros2.dds import Participant, domain_id
from himm_services.ros2.names import dds_topic
from himm_services.runtime.bus import Bus, Flow, Inbound, Inbox
from himm_services.runtime.process import Runtime


def odometry_of(message: object, robot: str, seq: int) -> Odometry | None:
    """himm odometry of a nav_msgs/Odometry; None if its numbers are not finite."""
    p = message.pose.pose  # type: ignore[attr-defined]
    twist = message.twist.twist  # type: ignore[attr-defined]
    stamp = message.header.stamp  # type: ignore[attr-defined]
    yaw = quaternion_yaw(p.orientation.x, p.orientation.y, p.orientation.z, p.orientation.w)
    values = (p.position.x, p.position.y, yaw, twist.linear.x, twist.angular.z)
    if not all(math.isfinite(v) for v in values):
        return None
    return Odometry(
        robot_id=robot,
        seq=seq,
        stamp_ns=time_ns(stamp.sec, stamp.nanosec) or time.time_ns(),
        frame_id="odom",
        x_m=float(p.position.x),
        y_m=float(p.position.y),
        yaw_rad=yaw,
        speed_mps=abs(float(twist.linear.x)),
        yaw_rate_radps=float(twist.angular.z),
    )


def serve_ros2(settings: DriveSettings, runtime: Runtime) -> None:
    robot = settings.robots[0]
    T = RosTypes(settings.ros_distro)
    dds = Participant(domain_id(settings.ros_domain_id))
    odom_reader = dds.reader(dds_topic(settings.ros_odom_topic), T.Odometry, qos.SENSOR)
    cmd_writer = dds.writer(dds_topic(settings.ros_cmd_vel_topic), T.Twist, qos.DEFAULT)
    limits = DriveLimits(
        settings.max_speed_mps, settings.max_accel_mps2, settings.max_decel_mps2, settings.watchdog_s
    )
    limiter = CommandLimiter(limits)
    steering = TwistLimits(max_yaw_rate=settings.max_yaw_rate_radps)
    with Bus(settings, "drive-gateway") as bus:
        commands: Inbox[Inbound] = Inbox(maxlen=1024)
        bus.subscribe(keys.drive_cmd_key(robot), "drive_cmd", commands)
        bus.liveliness_token(robot)
        odom_pub = bus.publisher(keys.odom_key(robot), Odometry, Flow.POSE)
        states = StateReporter(
            bus.publisher(keys.drive_state_key(robot), RobotState, Flow.POSE), settings.state_hz
        )
        last_odom: Odometry | None = None
        publish_status = bus.status_publisher(robot)
        period = 1.0 / settings.rate_hz
        next_tick = time.monotonic()
        yaw: float | None = None
        seq = trips = 0
        while not runtime.stopping.is_set():
            now = time.monotonic()
            take_commands(commands, bus, robot, limiter, now, states.last_command)
            try:
                samples = odom_reader.take(N=64)
            except Exception:  # noqa: BLE001 - a malformed sample from the DDS side
                bus.counters.add("malformed_ros_odometry")
                samples = []
            for sample in samples:
                odom = odometry_of(sample, robot, seq + 1)
                if odom is None:
                    bus.counters.add("malformed_ros_odometry")
                    continue
                seq, yaw, last_odom = seq + 1, odom.yaw_rad, odom
                odom_pub.put(odom)
            if now >= next_tick:
                speed, heading = limiter.step(now, period)
                if limiter.watchdog_tripped or yaw is None:
                    forward, rate = 0.0, 0.0  # a zero Twist: the robot's controller brakes
                else:
                    forward, rate = twist_toward(speed, heading, yaw, steering)
                cmd_writer.write(
                    T.Twist(
                        linear=T.Vector3(x=forward, y=0.0, z=0.0), angular=T.Vector3(x=0.0, y=0.0, z=rate)
                    )
                )
                trips = report_trips(limiter, bus, trips)
                next_tick = max(next_tick + period, now)
            states.publish(last_odom, limiter, now)  # once a pose has come
            if runtime.status_due(settings.status_period_s):
                publish_status(
                    "ok" if seq else "degraded", "driving" if seq else "no odometry from the robot yet"
                )
            time.sleep(0.002)
