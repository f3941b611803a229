"""The drive gateway's serial backend: limited commands out, odometry in.

One robot per gateway (the first of HIMM_ROBOTS). Every 20 ms the limiter's output
(speed cap, acceleration and braking limits, 300 ms watchdog) goes to the controller
as ``$DRV``; each ``$ODO`` line becomes an :class:`Odometry` message. Once a pose has
come, a :class:`RobotState` (the last pose, command and watchdog) goes out at ``state_hz``.
"""

from __future__ import annotations

import math
import time

from himm.drive.limits import CommandLimiter, DriveLimits
from himm.wire import keys
from himm.wire.messages import Odometry, RobotState
from himm.wire.serial import ClockMapper, DriveSetpoint, OdometrySample
from himm_services.drive_gateway.commands import StateReporter, report_trips, take_commands
from himm_services.drive_gateway.service import DriveSettings
from himm_services.runtime.bus import Bus, Flow, Inbound, Inbox
from himm_services.runtime.process import Runtime
from himm_services.runtime.serial_link import SerialLink


def serve_serial(settings: DriveSettings, runtime: Runtime) -> None:
    robot = settings.robots[0]
    with Bus(settings, "drive-gateway") as bus:
        link = SerialLink(settings.serial_port, settings.serial_baud, bus.counters)
        commands: Inbox[Inbound] = Inbox(maxlen=1024)
        bus.subscribe(keys.drive_cmd_key(robot), "drive_cmd", commands)
        bus.liveliness_token(robot)
        odom_pub = bus.publisher(keys.odom_key(robot), Odometry, Flow.POSE)
        states = StateReporter(
            bus.publisher(keys.drive_state_key(robot), RobotState, Flow.POSE), settings.state_hz
        )
        publish_status = bus.status_publisher(robot)
        limiter = CommandLimiter(
            DriveLimits(
                settings.max_speed_mps, settings.max_accel_mps2, settings.max_decel_mps2, settings.watchdog_s
            )
        )
        clock = ClockMapper()
        period = 1.0 / settings.rate_hz
        next_tick = time.monotonic()
        last_yaw: float | None = None
        last_t: float | None = None
        seq = 0
        trips = 0
        last_odom: Odometry | None = None
        try:
            while not runtime.stopping.is_set():
                now = time.monotonic()
                take_commands(commands, bus, robot, limiter, now, states.last_command)
                while (item := link.inbox.take(timeout=0)) is not None:
                    sentence, arrived = item
                    if not isinstance(sentence, OdometrySample):
                        bus.counters.add("serial_unexpected")
                        continue
                    t = clock.host_time(sentence.t_us, arrived)
                    yaw = sentence.yaw_mrad / 1000.0
                    rate = (
                        0.0
                        if last_yaw is None or last_t is None or t <= last_t
                        else math.remainder(yaw - last_yaw, 2 * math.pi) / (t - last_t)
                    )
                    last_yaw, last_t = yaw, t
                    seq += 1
                    last_odom = Odometry(
                        robot_id=robot,
                        seq=seq,
                        stamp_ns=round(t * 1e9),
                        frame_id="odom",
                        x_m=sentence.x_mm / 1000.0,
                        y_m=sentence.y_mm / 1000.0,
                        yaw_rad=yaw,
                        speed_mps=sentence.speed_mm_s / 1000.0,
                        yaw_rate_radps=rate,
                    )
                    odom_pub.put(last_odom)
                if now >= next_tick:
                    speed, heading = limiter.step(now, period)
                    link.send(DriveSetpoint(round(speed * 1000), round(heading * 1000)))
                    trips = report_trips(limiter, bus, trips)
                    next_tick = max(next_tick + period, now)
                states.publish(last_odom, limiter, now)  # once a pose has come
                if runtime.status_due(settings.status_period_s):
                    publish_status(
                        "ok" if seq else "degraded", "driving" if seq else "no odometry from the drive yet"
                    )
                time.sleep(0.002)
        finally:
            link.close()
