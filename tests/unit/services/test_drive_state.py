"""The drive gateway's robot state (``himm/{robot}/drive/state``): the last command, its
age and the watchdog, from every backend's core, on the limiter's (simulated) clock."""

from __future__ import annotations

from collections import defaultdict

import pytest

from himm.drive.limits import CommandLimiter, DriveLimits
from himm.wire import keys
from himm.wire.codec import decode, encode
from himm.wire.messages import MAX_COMMAND_AGE_S, DriveCommand, Odometry, RobotState
from himm_services.drive_gateway.commands import Every, LastCommand, StateReporter, robot_state, state_of
from himm_services.drive_gateway.service import DriveSettings
from himm_services.drive_gateway.simulated_backend import SimDrive


class RecordingBus:
    """Publishers that keep what is put, per key."""

    def __init__(self) -> None:
        self.puts: dict[str, list[object]] = defaultdict(list)

    def publisher(self, key: str, *args: object) -> _Publisher:
        return _Publisher(self.puts[key])


class _Publisher:
    def __init__(self, into: list[object]) -> None:
        self.into = into

    def put(self, message: object) -> None:
        self.into.append(message)


def command(seq: int, source: str = "vfh+", speed: float = 0.5) -> DriveCommand:
    return DriveCommand("r1", seq, 0, speed, 0.0, source)


def test_every_is_due_once_per_period_without_bursts() -> None:
    every = Every(0.2)
    assert every.due(10.0) and not every.due(10.1) and every.due(10.21)
    assert not every.due(10.39) and every.due(10.41)  # on the period, not 0.2 s after 10.21
    assert every.due(15.0)  # late by seconds: due once ...
    assert not every.due(15.01) and not every.due(15.19) and every.due(15.21)  # ... then every 0.2 s


def test_a_reporter_publishes_numbered_states_at_its_rate_once_a_pose_has_come() -> None:
    published: list[RobotState] = []
    reporter = StateReporter(_Publisher(published), 5.0)  # type: ignore[arg-type]
    limiter = CommandLimiter(DriveLimits(watchdog=0.3))
    reporter.publish(None, limiter, 10.0)
    assert published == []  # no pose yet
    odom = Odometry("r1", 1, 0, "odom", 1.0, 2.0, 0.5, 0.3, 0.0)
    reporter.last_command.take(command(3), 10.0)
    limiter.command(0.5, 0.0, 10.0)
    for now in (10.05, 10.1, 10.26, 10.3, 10.47):
        reporter.publish(odom, limiter, now)
    assert [s.seq for s in published] == [1, 2, 3]  # at 10.05, 10.26 and 10.47: 5 Hz
    assert published[0].command_seq == 3 and published[0].x_m == 1.0
    assert published[0].command_age_s == pytest.approx(0.05)


def test_the_last_command_ages_up_to_the_cap() -> None:
    last = LastCommand()
    assert last.age(5.0) == MAX_COMMAND_AGE_S and (last.source, last.seq) == ("", 0)
    last.take(command(7), 10.0)
    assert last.age(10.25) == 0.25 and (last.source, last.seq, last.speed_mps) == ("vfh+", 7, 0.5)
    assert last.age(9.0) == 0.0  # a clock that steps back gives no negative age
    assert last.age(10.0 + 10 * MAX_COMMAND_AGE_S) == MAX_COMMAND_AGE_S


def test_a_state_says_the_watchdog_holds_the_robot_until_a_command_and_after_commands_stop() -> None:
    limiter = CommandLimiter(DriveLimits(watchdog=0.3))
    last = LastCommand()

    def state(now: float, collision: str | None = None) -> RobotState:
        return robot_state("r1", 1, 5, (1.0, 2.0, 0.5), 0.25, "odom", last, limiter, now, collision)

    first = state(0.0)
    assert first.watchdog_stopped and first.command_source == "" and first.command_age_s == MAX_COMMAND_AGE_S
    assert not first.collided and first.collision_what == ""
    limiter.command(0.5, 0.0, 1.0)
    last.take(command(3), 1.0)
    limiter.step(1.02, 0.02)
    driving = state(1.1)
    assert not driving.watchdog_stopped
    assert (driving.command_source, driving.command_seq, driving.command_speed_mps) == ("vfh+", 3, 0.5)
    assert driving.command_age_s == pytest.approx(0.1)
    assert (driving.x_m, driving.y_m, driving.yaw_rad, driving.speed_mps) == (1.0, 2.0, 0.5, 0.25)
    limiter.step(1.3, 0.02)  # commands stop: the watchdog trips
    assert state(1.3).watchdog_stopped and state(1.3).command_source == "vfh+"
    hit = state(1.4, "person")
    assert hit.collided and hit.collision_what == "person"
    assert decode(encode(hit)) == hit


def test_the_serial_and_ros2_backends_state_is_their_last_odometry() -> None:
    limiter = CommandLimiter(DriveLimits())
    odom = Odometry("r1", 9, 123, "odom", 1.5, -2.0, 3.0, 0.4, 0.1)
    state = state_of(odom, 4, LastCommand(), limiter, 0.0)
    assert (state.robot_id, state.seq, state.stamp_ns, state.frame_id) == ("r1", 4, 123, "odom")
    assert (state.x_m, state.y_m, state.yaw_rad, state.speed_mps) == (1.5, -2.0, 3.0, 0.4)
    assert state.watchdog_stopped and not state.collided


def test_the_simulated_drive_publishes_its_state_on_drive_state() -> None:
    settings = DriveSettings(course="corridor", robots=["r1"])
    bus = RecordingBus()
    drive = SimDrive("r1", settings, bus, 0)  # type: ignore[arg-type]
    dt = 1.0 / settings.rate_hz
    drive.publish_state(1)
    for i in range(50):  # 1 s at 0.5 m/s ahead
        drive.on_command(command(i + 1))
        drive.step(dt, 0, publish=False)
    drive.publish_state(2)
    while not drive.limiter.watchdog_tripped:  # then nothing
        drive.step(dt, 0, publish=False)
    drive.publish_state(3)
    states = bus.puts[keys.drive_state_key("r1")]
    assert all(isinstance(s, RobotState) for s in states)
    idle, driving, stopped = states
    assert (
        isinstance(idle, RobotState) and isinstance(driving, RobotState) and isinstance(stopped, RobotState)
    )
    assert idle.watchdog_stopped and idle.command_seq == 0 and idle.seq == 1
    assert not driving.watchdog_stopped and (driving.command_source, driving.command_seq) == ("vfh+", 50)
    assert driving.speed_mps > 0.1 and driving.frame_id == "odom" and driving.stamp_ns == 2
    assert 0.0 <= driving.command_age_s <= dt + 1e-9
    assert stopped.watchdog_stopped and stopped.command_seq == 50 and stopped.seq == 3
    assert settings.watchdog_s - dt <= stopped.command_age_s <= settings.watchdog_s + dt
    assert not stopped.collided


def test_state_hz_defaults_to_5_and_is_bounded() -> None:
    assert DriveSettings().state_hz == 5.0
    for bad in (0.1, 100.0):
        with pytest.raises(ValueError, match="state_hz"):
            DriveSettings(state_hz=bad)
