"""Ring geometry, firing schedule and pose interpolation (in-motion sampling)."""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from himm.sensing.poses import Pose, PoseHistory, interpolate_poses, wrap_angle
from himm.sensing.ring import SonarRing


def test_ring_has_24_sensors_every_15_degrees() -> None:
    ring = SonarRing()
    angles = ring.mount_angles()
    assert angles.shape == (24,)
    steps = np.diff(np.unwrap(angles))
    assert np.allclose(steps, math.radians(15))


def test_firing_schedule_covers_the_scan_once_per_sensor() -> None:
    ring = SonarRing()
    order = ring.firing_order()
    assert sorted(order.tolist()) == list(range(24))
    assert order[:5].tolist() == [0, 6, 12, 18, 1]  # quadrant groups, round-robin
    offsets = ring.firing_offsets()
    assert offsets.min() == 0.0 and offsets.max() == pytest.approx(0.160 * 23 / 24)
    assert np.allclose(np.sort(offsets), np.arange(24) * 0.160 / 24)
    assert offsets[6] == pytest.approx(0.160 / 24)  # the second to fire


def test_sensor_poses_for_one_robot_pose() -> None:
    ring = SonarRing(radius=0.4)
    ox, oy, axis = ring.sensor_poses(1.0, 2.0, math.pi / 2)
    assert axis[0] == pytest.approx(math.pi / 2)  # sensor 0 looks forward
    assert (ox[0], oy[0]) == pytest.approx((1.0, 2.4))
    assert (ox[6], oy[6]) == pytest.approx((0.6, 2.0))  # sensor 6 looks left of forward


def test_each_reading_uses_the_pose_at_its_own_firing_instant() -> None:
    """At 0.78 m/s a scan spans 12.5 cm: the last sensor fires from 12 cm further on."""
    ring = SonarRing(radius=0.0)
    times = [0.0, 1.0]
    xs, ys, yaws = [0.0, 0.78], [0.0, 0.0], [0.0, 0.0]
    fire = ring.firing_offsets()
    px, py, pyaw = interpolate_poses(fire, times, xs, ys, yaws)
    ox, _, _ = ring.sensor_poses(px, py, pyaw)
    last = int(np.argmax(fire))
    assert ox[last] - ox[0] == pytest.approx(0.78 * fire[last])
    assert ox[last] == pytest.approx(0.78 * 0.160 * 23 / 24)


def test_yaw_interpolates_across_pi() -> None:
    _, _, yaw = interpolate_poses([0.5], [0.0, 1.0], [0, 0], [0, 0], [math.pi - 0.1, -math.pi + 0.1])
    assert abs(abs(yaw[0]) - math.pi) < 1e-9


def test_pose_history_clamps_and_rejects_going_back_in_time() -> None:
    history = PoseHistory(max_samples=3)
    with pytest.raises(LookupError):
        history.at(0.0)
    for t in range(5):
        history.append(float(t), Pose(float(t), 0.0, 0.0))
    assert len(history) == 3 and history.span == (2.0, 4.0)
    assert history.at(3.25).x == pytest.approx(3.25)
    assert history.at(0.0).x == 2.0 and history.at(9.0).x == 4.0
    with pytest.raises(ValueError):
        history.append(1.0, Pose(0.0, 0.0, 0.0))


@settings(max_examples=200, deadline=None)
@given(
    st.floats(-0.78, 0.78),
    st.floats(-math.pi, math.pi),
    st.floats(-2.1, 2.1),  # yaw rate up to 120 deg/s
    st.floats(0.0, 0.1),
)
def test_newer_instants_are_extrapolated_at_the_last_velocity_up_to_the_limit(
    speed: float, yaw0: float, yaw_rate: float, ahead: float
) -> None:
    history = PoseHistory()
    for k in range(5):  # 25 Hz samples of steady motion along x, turning in place
        t = 0.04 * k
        history.append(t, Pose(speed * t, 1.0, float(wrap_angle(yaw0 + yaw_rate * t))))
    x, y, yaw = history.at_many([0.1, 0.16 + ahead], max_extrapolation_s=0.05)
    used = min(ahead, 0.05)
    assert x[0] == pytest.approx(0.1 * speed) and x[1] == pytest.approx(speed * (0.16 + used))
    assert y[1] == pytest.approx(1.0) and -math.pi <= yaw[1] < math.pi
    assert abs(float(wrap_angle(yaw[1] - (yaw0 + yaw_rate * (0.16 + used))))) < 1e-9
    held_x, _, held_yaw = history.at_many([0.16 + ahead])  # the default holds the newest pose
    assert held_x[0] == pytest.approx(0.16 * speed)
    assert abs(float(wrap_angle(held_yaw[0] - (yaw0 + yaw_rate * 0.16)))) < 1e-9


def test_one_sample_or_older_instants_are_never_extrapolated() -> None:
    history = PoseHistory()
    history.append(1.0, Pose(2.0, 3.0, 0.5))
    assert history.at_many([1.03], max_extrapolation_s=0.05)[0][0] == 2.0
    history.append(2.0, Pose(3.0, 3.0, 0.5))
    x, _, _ = history.at_many([0.0, 1.5, 2.02], max_extrapolation_s=0.05)
    assert x.tolist() == pytest.approx([2.0, 2.5, 3.02])


@settings(max_examples=200, deadline=None)
@given(st.floats(-1e4, 1e4), st.floats(-math.pi, math.pi), st.floats(-3.0, 3.0), st.floats(0, 1))
def test_interpolated_yaw_lies_on_the_short_arc(x: float, yaw0: float, turn: float, f: float) -> None:
    yaw1 = float(wrap_angle(yaw0 + turn))
    _, _, yaw = interpolate_poses([f], [0.0, 1.0], [x, x], [0, 0], [yaw0, yaw1])
    assert -math.pi <= yaw[0] < math.pi
    assert abs(float(wrap_angle(yaw[0] - (yaw0 + f * turn)))) < 1e-6


def test_ring_parameters_are_validated() -> None:
    with pytest.raises(ValueError, match="groups"):
        SonarRing(groups=5)
    with pytest.raises(ValueError, match="radius"):
        SonarRing(radius=-1.0)
    with pytest.raises(ValueError, match="sensor index"):
        SonarRing().sensor_poses(0, 0, 0, sensors=[24])


def test_a_25_hz_pose_source_carried_forward_places_the_scans_late_firings_while_steering() -> None:
    from himm.simulation.course_files import load_course
    from himm.simulation.simulator import Simulation

    sim = Simulation(load_course("cluttered"), seed=0)
    times, poses = [], []
    for k in range(1000):  # 20 s at full speed, steering back and forth at the drive's limit
        sim.command(0.78, sim.course.start.yaw + 1.2 * math.sin(0.03 * k))
        sim.advance(0.02)
        times.append(sim.time)
        poses.append(sim.true_pose)
    t, p = np.array(times), np.array(poses)
    ring = SonarRing()
    offsets = ring.firing_offsets()[ring.firing_order()]
    errors: dict[float, list[float]] = {0.0: [], 0.05: []}
    for due in np.arange(1.0, 19.0, 0.16):  # a scan is published once its last sensor has fired
        history = PoseHistory()
        for i in range(0, len(t), 2):  # what a 25 Hz source has delivered by then
            if t[i] <= due:
                history.append(t[i], Pose(*p[i]))
        fire = due - 0.16 + offsets
        x, y, yaw = (np.interp(fire, t, c) for c in (p[:, 0], p[:, 1], np.unwrap(p[:, 2])))
        for limit, errs in errors.items():
            hx, hy, hyaw = history.at_many(fire, limit)
            end = np.hypot(
                hx + 2 * np.cos(hyaw) - x - 2 * np.cos(yaw), hy + 2 * np.sin(hyaw) - y - 2 * np.sin(yaw)
            )
            errs.extend(end.tolist())
    held, carried = np.percentile(errors[0.0], 99), np.percentile(errors[0.05], 99)
    assert held > 0.02 and carried < 0.005  # a 2 m reading's end: cm off when held, mm when carried


@settings(max_examples=300, deadline=None)
@given(
    st.lists(
        st.tuples(st.floats(0.001, 0.1), st.floats(-5, 5), st.floats(-5, 5), st.floats(-math.pi, math.pi)),
        min_size=1,
        max_size=12,
    ),
    st.lists(st.floats(-0.2, 1.5), min_size=1, max_size=24),
)
def test_the_compiled_interpolation_draws_the_same_line_as_numpys(
    steps: list[tuple[float, float, float, float]], instants: list[float]
) -> None:
    """Against np.interp over the unwrapped samples (how it was computed before)."""
    ts = np.cumsum([s[0] for s in steps])
    xs, ys, yaws = (np.array([s[k] for s in steps]) for k in (1, 2, 3))
    t = np.array(instants)
    x, y, yaw = interpolate_poses(t, ts, xs, ys, yaws)
    assert np.allclose(x, np.interp(t, ts, xs), rtol=0, atol=1e-9)
    assert np.allclose(y, np.interp(t, ts, ys), rtol=0, atol=1e-9)
    want_yaw = np.interp(t, ts, np.unwrap(yaws))
    assert np.all(np.abs(wrap_angle(yaw - want_yaw)) < 1e-9)
    assert np.all((-math.pi <= yaw) & (yaw < math.pi))
    history = PoseHistory(max_samples=len(steps))
    for k, tk in enumerate(ts):
        history.append(float(tk), Pose(float(xs[k]), float(ys[k]), float(yaws[k])))
    hx, hy, hyaw = history.at_many(t)
    assert (hx.tolist(), hy.tolist(), hyaw.tolist()) == (x.tolist(), y.tolist(), yaw.tolist())
