"""What every hardware backend of the drive gateway does with drive commands: hand the
fresh ones to the limiter, remember the last one (:class:`LastCommand`), report the
watchdog's trips in the status counters, and sum it all up with the pose in a
:class:`~himm.wire.messages.RobotState` (:func:`robot_state`, paced by :class:`Every`).

:class:`StateReporter` publishes them for the serial and ROS 2 backends.
:func:`robot_state`, :class:`LastCommand` and :class:`Every` are pure (no bus, no clock
of their own: times are the caller's, seconds on the limiter's clock)."""

from __future__ import annotations

from dataclasses import dataclass

from himm.drive.limits import CommandLimiter
from himm.wire.messages import MAX_COMMAND_AGE_S, DriveCommand, Odometry, RobotState
from himm_services.runtime.bus import Bus, Inbound, Inbox, TypedPublisher


@dataclass
class LastCommand:
    """The last drive command the gateway applied: its source, seq and speed [m/s], and
    when it arrived [s, the limiter's clock; None: none yet]."""

    source: str = ""
    seq: int = 0
    speed_mps: float = 0.0
    arrived_at: float | None = None

    def take(self, cmd: DriveCommand, now: float) -> None:
        self.source, self.seq, self.speed_mps, self.arrived_at = cmd.source, cmd.seq, cmd.speed_mps, now

    def age(self, now: float) -> float:
        """Seconds since it arrived, 0..MAX_COMMAND_AGE_S (the cap also when none has)."""
        if self.arrived_at is None:
            return MAX_COMMAND_AGE_S
        return min(max(now - self.arrived_at, 0.0), MAX_COMMAND_AGE_S)


class Every:
    """Says when something done every ``period_s`` [s] is due; a late caller does not
    get a burst to catch up."""

    def __init__(self, period_s: float) -> None:
        self.period_s = period_s
        self._next: float | None = None

    def due(self, now: float) -> bool:
        if self._next is not None and now < self._next:
            return False
        following = None if self._next is None else self._next + self.period_s
        # On time: keep the phase; a period or more late: start again from now.
        self._next = following if following is not None and following > now else now + self.period_s
        return True


def watchdog_stopped(limiter: CommandLimiter) -> bool:
    """The limiter's watchdog holds the robot stopped: no command within its period, or none yet."""
    return limiter.last_command_at is None or limiter.watchdog_tripped


def robot_state(
    robot: str,
    seq: int,
    stamp_ns: int,
    pose: tuple[float, float, float],
    speed_mps: float,
    frame_id: str,
    last: LastCommand,
    limiter: CommandLimiter,
    now: float,
    collision_what: str | None = None,
) -> RobotState:
    """The robot's state at ``now`` [s, the limiter's clock]: ``pose`` (x [m], y [m],
    yaw [rad, CCW from +x]) in ``frame_id`` at ``stamp_ns`` [ns], its speed [m/s], the
    last command and the watchdog; ``collision_what`` what it collided with (None: no
    collision; a real drive never reports one)."""
    x, y, yaw = pose
    return RobotState(
        robot_id=robot,
        seq=seq,
        stamp_ns=stamp_ns,
        frame_id=frame_id,
        x_m=x,
        y_m=y,
        yaw_rad=yaw,
        speed_mps=speed_mps,
        command_source=last.source,
        command_seq=last.seq,
        command_speed_mps=last.speed_mps,
        command_age_s=last.age(now),
        watchdog_stopped=watchdog_stopped(limiter),
        collided=collision_what is not None,
        collision_what=collision_what or "",
    )


def state_of(odom: Odometry, seq: int, last: LastCommand, limiter: CommandLimiter, now: float) -> RobotState:
    """The robot's state at ``now`` [s, monotonic] from its last odometry (a real drive
    reports no collision)."""
    return robot_state(
        odom.robot_id,
        seq,
        odom.stamp_ns,
        (odom.x_m, odom.y_m, odom.yaw_rad),
        odom.speed_mps,
        odom.frame_id,
        last,
        limiter,
        now,
    )


class StateReporter:
    """A backend's robot states from its last odometry: :meth:`publish` at most every
    ``1 / hz`` seconds, numbered, with the last command (:attr:`last_command`, which
    :func:`take_commands` keeps) and the limiter's watchdog."""

    def __init__(self, publisher: TypedPublisher[RobotState], hz: float) -> None:
        self.last_command = LastCommand()
        self._publisher = publisher
        self._timer = Every(1.0 / hz)
        self._seq = 0

    def publish(self, odom: Odometry | None, limiter: CommandLimiter, now: float) -> None:
        """The state at ``now`` [s, monotonic], if one is due (and a pose has come)."""
        if odom is not None and self._timer.due(now):
            self._seq += 1
            self._publisher.put(state_of(odom, self._seq, self.last_command, limiter, now))


def take_commands(
    commands: Inbox[Inbound],
    bus: Bus,
    robot: str,
    limiter: CommandLimiter,
    now: float,
    last: LastCommand,
) -> None:
    """Every queued drive command for ``robot`` to the limiter (and ``last``), at ``now``
    [s, monotonic]."""
    while (inbound := commands.take(timeout=0)) is not None:
        cmd = bus.decode(inbound, DriveCommand)
        if cmd is not None and cmd.robot_id == robot:
            limiter.command(cmd.speed_mps, cmd.heading_rad, now)
            last.take(cmd, now)


def report_trips(limiter: CommandLimiter, bus: Bus, reported: int) -> int:
    """Count the watchdog trips since ``reported`` (``watchdog_trips``) and how long after
    the last command the last one came (``watchdog_last_trip_ms``); the trips now."""
    if limiter.trips != reported:
        bus.counters.add("watchdog_trips", limiter.trips - reported)
        bus.counters.set("watchdog_last_trip_ms", round((limiter.last_trip_after or 0) * 1000))
    return limiter.trips
