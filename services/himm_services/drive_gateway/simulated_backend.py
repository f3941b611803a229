"""The ``sim`` backend of ``himm service drive-gateway`` (see :mod:`himm_services.drive_gateway.service`)."""

from __future__ import annotations

import math
import time

from himm.drive.limits import CommandLimiter, DriveLimits
from himm.simulation.course_files import load_course
from himm.simulation.simulator import Simulation
from himm.wire import keys
from himm.wire.messages import DriveCommand, Odometry, RobotState, SimTruth
from himm_services.drive_gateway.commands import Every, LastCommand, robot_state
from himm_services.drive_gateway.service import DriveSettings
from himm_services.runtime.bus import Bus, Flow, Inbound, Inbox
from himm_services.runtime.process import LogLimiter, Runtime

#: Below this the robot stands [m/s].
STANDSTILL_MPS = 0.01


class SimDrive:
    """The sim backend for one robot: limiter -> simulator, stepped on the wall clock."""

    def __init__(self, robot: str, settings: DriveSettings, bus: Bus, started_ns: int) -> None:
        self.robot = robot
        course = load_course(settings.course)
        self.sim = Simulation(course, seed=settings.seed)
        self.limiter = CommandLimiter(
            DriveLimits(
                settings.max_speed_mps, settings.max_accel_mps2, settings.max_decel_mps2, settings.watchdog_s
            ),
            heading=course.start.yaw,
        )
        self.odom_pub = bus.publisher(keys.odom_key(robot), Odometry, Flow.POSE)
        self.truth_pub = bus.publisher(keys.sim_truth_key(robot), SimTruth, Flow.POSE)
        self.state_pub = bus.publisher(keys.drive_state_key(robot), RobotState, Flow.POSE)
        self.last_command = LastCommand()
        self.state_seq = 0
        self.started_ns = started_ns
        self.seq = 0
        self.last_yaw = course.start.yaw
        self.last_stamp_ns = 0
        self.stops_seen = 0  # watchdog trips whose standstill has been timed
        self.last_stop_after: float | None = None  # last command -> standstill [s]

    def on_command(self, cmd: DriveCommand) -> None:
        # Stamped on the simulation clock, which the watchdog measures in: it advances
        # in fixed steps, so a late wake-up of this loop cannot stretch the 300 ms.
        self.limiter.command(cmd.speed_mps, cmd.heading_rad, self.sim.time)
        self.last_command.take(cmd, self.sim.time)

    def step(self, dt: float, stamp_ns: int, publish: bool) -> None:
        """Advance the simulated drive one fixed step of ``dt`` [s]."""
        speed, heading = self.limiter.step(self.sim.time, dt)
        self.sim.command(speed, heading)
        self.sim.advance(dt)
        limiter = self.limiter
        if limiter.trips > self.stops_seen and limiter.watchdog_tripped and self.sim.speed < STANDSTILL_MPS:
            self.stops_seen = limiter.trips
            assert limiter.last_command_at is not None  # a trip follows a command
            self.last_stop_after = self.sim.time - limiter.last_command_at
        if publish:
            self.publish(dt, stamp_ns)

    def publish(self, dt: float, stamp_ns: int) -> None:
        self.seq += 1
        true, odom = self.sim.true_pose, self.sim.odometry
        elapsed = max(dt, (stamp_ns - self.last_stamp_ns) / 1e9) if self.last_stamp_ns else dt
        self.last_stamp_ns = stamp_ns
        yaw_rate = math.remainder(odom.yaw - self.last_yaw, 2 * math.pi) / elapsed
        self.last_yaw = odom.yaw
        self.odom_pub.put(
            Odometry(
                robot_id=self.robot,
                seq=self.seq,
                stamp_ns=stamp_ns,
                frame_id="odom",
                x_m=odom.x,
                y_m=odom.y,
                yaw_rad=odom.yaw,
                speed_mps=self.sim.speed,
                yaw_rate_radps=yaw_rate,
            )
        )
        c = self.sim.collision
        self.truth_pub.put(
            SimTruth(
                robot_id=self.robot,
                seq=self.seq,
                stamp_ns=stamp_ns,
                sim_time_s=self.sim.time,
                frame_id="map",
                x_m=true.x,
                y_m=true.y,
                yaw_rad=true.yaw,
                speed_mps=self.sim.speed,
                collided=c is not None,
                collision_what=c.what if c else "",
                collision_stamp_ns=self.started_ns + round(c.t * 1e9) if c else 0,
                collision_x_m=c.x if c else 0.0,
                collision_y_m=c.y if c else 0.0,
            )
        )

    def state(self, stamp_ns: int) -> RobotState:
        """The robot's state now: the odometry's pose, the last command (aged on the
        simulation clock, as the watchdog is), the simulator's collision."""
        odom, c = self.sim.odometry, self.sim.collision
        self.state_seq += 1
        return robot_state(
            self.robot,
            self.state_seq,
            stamp_ns,
            (odom.x, odom.y, odom.yaw),
            self.sim.speed,
            "odom",
            self.last_command,
            self.limiter,
            self.sim.time,
            collision_what=c.what if c else None,
        )

    def publish_state(self, stamp_ns: int) -> None:
        self.state_pub.put(self.state(stamp_ns))


def serve_sim(settings: DriveSettings, runtime: Runtime) -> None:
    """Every robot of ``settings.robots`` simulated on the course, paced to the wall clock."""
    with Bus(settings, "drive-gateway") as bus:
        commands: Inbox[Inbound] = Inbox(maxlen=1024)
        for robot in settings.robots:
            bus.subscribe(keys.drive_cmd_key(robot), "drive_cmd", commands)
            bus.liveliness_token(robot)
        started_ns = time.time_ns()
        drives = {r: SimDrive(r, settings, bus, started_ns) for r in settings.robots}
        status = {r: bus.status_publisher(r) for r in settings.robots}
        period = 1.0 / settings.rate_hz
        publish_period = 1.0 / settings.publish_hz
        next_publish = time.monotonic()
        state_timer = Every(1.0 / settings.state_hz)
        next_tick = time.monotonic()
        trips_logged = dict.fromkeys(drives, 0)
        stops_logged = dict.fromkeys(drives, 0)
        trip_log = LogLimiter(10.0)
        while not runtime.stopping.is_set():
            now = time.monotonic()
            while (inbound := commands.take(timeout=0)) is not None:
                cmd = bus.decode(inbound, DriveCommand)
                if cmd is None:
                    continue
                drive = drives.get(cmd.robot_id)
                if drive is None or keys.robot_from_key(inbound.key) != cmd.robot_id:
                    bus.counters.add("commands_not_served")
                    continue
                drive.on_command(cmd)
            if now >= next_tick:
                dt = period  # fixed simulation steps, paced to the wall clock
                stamp = time.time_ns()
                publish = now >= next_publish
                if publish:
                    next_publish = max(next_publish + publish_period, now - publish_period)
                publish_state = state_timer.due(now)
                for robot, drive in drives.items():
                    drive.step(dt, stamp, publish)
                    if publish_state:
                        drive.publish_state(stamp)
                    if drive.limiter.trips != trips_logged[robot]:
                        trips_logged[robot] = drive.limiter.trips
                        after_ms = round((drive.limiter.last_trip_after or 0.0) * 1000)
                        bus.counters.add("watchdog_trips")
                        bus.counters.set("watchdog_last_trip_ms", after_ms)
                        held = trip_log.allow(robot)  # every trip is counted; logged at most every 10 s
                        if held is not None:
                            runtime.log.warning(
                                "%s: no drive command for %d ms, stopping the robot%s",
                                robot,
                                after_ms,
                                f" ({held} more trips since the last message)" if held else "",
                            )
                    if drive.stops_seen != stops_logged[robot] and drive.last_stop_after is not None:
                        stops_logged[robot] = drive.stops_seen
                        # How long from the last command until the robot stood (braking included).
                        bus.counters.set("watchdog_last_stop_ms", round(drive.last_stop_after * 1000))
                next_tick += period
                if next_tick < now:  # fell behind (a stall): re-anchor rather than burst
                    next_tick = now + period
            if runtime.status_due(settings.status_period_s):
                for robot, publish_status in status.items():
                    c = drives[robot].sim.collision
                    publish_status(
                        "degraded" if c else "ok",
                        f"collided with {c.what} at t={c.t:.2f}s" if c else "driving",
                    )
            # Commands take effect at the next step (they are stamped on the simulation
            # clock), so waking before it would only burn CPU the reaction path needs.
            time.sleep(max(0.0, next_tick - time.monotonic()))
