"""The simulated robot world: a course, a synchro-drive robot with a sonar ring, a clock.

One :meth:`Simulation.step_scan` advances simulated time by one panoramic scan
(160 ms by default). Within it the sensors fire one at a time at their own instants
(:class:`himm.sensing.ring.SonarRing` schedule) and the robot keeps moving between firings,
so each reading comes from the pose at its own firing instant, and the moving
objects stand where they are at that instant. The drive is integrated in one step
per firing interval (6.7 ms); collisions are checked after every step and located
to the microsecond by bisection.

Time is simulated: in process it runs as fast as the CPU allows; a service paces it
to the wall clock with :class:`himm.simulation.clock.RealTimePacer`.

Random streams (from ``np.random.SeedSequence(seed).spawn(4)``): sonar detection,
range noise, crosstalk, odometry drift. They are independent, so e.g. enabling drift
leaves the readings of the same run bit-for-bit unchanged.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
import numpy.typing as npt

from himm.sensing.poses import Pose
from himm.sensing.ring import SonarRing
from himm.simulation.clearance import BOUNDS, BodyClearance
from himm.simulation.course import Course, obstacle_name
from himm.simulation.robot import DriveState, Motion, Odometry, OdometryDrift, RobotParams, step
from himm.simulation.sonar import Sonar, SonarParams

FloatArray = npt.NDArray[np.float64]

_BISECTIONS = 24


@dataclass(frozen=True, slots=True)
class Collision:
    """The robot touched something: time [s], robot centre (x, y) [m] and what it hit."""

    t: float
    x: float
    y: float
    what: str


@dataclass(frozen=True, eq=False)
class Scan:
    """One panoramic scan: one entry per reading, in firing order.

    Attributes:
        t0: scan start [s].
        sensor: sensor index of each reading.
        t: firing instant [s].
        x, y, theta: true sensor origin [m] and acoustic axis [rad] in the map frame.
        range: measured range [m]; exactly ``r_max`` (2.0) means no echo.
        kind: how the reading came about (:data:`himm.simulation.sonar.DIRECT`, ...): ground truth
            for tests and metrics, not something a real sensor reports.
        robot_x, robot_y, robot_yaw: true robot (turret) pose at each firing.
        odom_x, odom_y, odom_yaw: odometry pose at each firing (= true without drift).
    """

    t0: float
    sensor: npt.NDArray[np.int64]
    t: FloatArray
    x: FloatArray
    y: FloatArray
    theta: FloatArray
    range: FloatArray
    kind: npt.NDArray[np.int8]
    robot_x: FloatArray
    robot_y: FloatArray
    robot_yaw: FloatArray
    odom_x: FloatArray
    odom_y: FloatArray
    odom_yaw: FloatArray
    ring: SonarRing

    def __len__(self) -> int:
        return int(self.sensor.size)

    def readings(self, odometry: bool = False) -> tuple[FloatArray, FloatArray, FloatArray, FloatArray]:
        """(x, y, theta, range) for :meth:`HistogramGrid.apply`: from the true sensor poses,
        or (``odometry=True``) from the poses the robot believes, as a real mapper would."""
        if not odometry:
            return self.x, self.y, self.theta, self.range
        ox, oy, th = self.ring.sensor_poses(self.odom_x, self.odom_y, self.odom_yaw, self.sensor)
        return ox, oy, th, self.range


class Simulation:
    """A course with one robot in it; see the module docstring.

    Args:
        course: the world.
        seed: seeds every random stream.
        robot: body and drive limits.
        sonar: sonar model parameters.
        ring: sensor ring geometry and firing schedule.
        drift: odometry error model; None (default) = perfect odometry.
    """

    def __init__(
        self,
        course: Course,
        seed: int = 0,
        *,
        robot: RobotParams | None = None,
        sonar: SonarParams | None = None,
        ring: SonarRing | None = None,
        drift: OdometryDrift | None = None,
    ) -> None:
        self.course = course
        self.seed = seed
        self.robot = robot if robot is not None else RobotParams()
        self.ring = ring if ring is not None else SonarRing()
        detect_ss, noise_ss, crosstalk_ss, drift_ss = np.random.SeedSequence(seed).spawn(4)
        self.sonar = Sonar(
            course.primitives,
            course.moving_radii(),
            [mo.surface == "smooth" for mo in course.moving_objects],
            sonar,
            moving_edge=[
                math.nan if mo.edge_detection is None else mo.edge_detection for mo in course.moving_objects
            ],
            detect_rng=np.random.default_rng(detect_ss),
            noise_rng=np.random.default_rng(noise_ss),
            crosstalk_rng=np.random.default_rng(crosstalk_ss),
        )
        self.drift = drift
        self._odometry = Odometry(course.start, drift, np.random.default_rng(drift_ss))
        self._order = self.ring.firing_order()
        offsets = self.ring.firing_offsets()[self._order]
        self._bounds = np.concatenate([offsets, [self.ring.scan_period]])  # firing instants + scan end
        self._state = DriveState(course.start.x, course.start.y, course.start.yaw, 0.0)
        self._speed_cmd = 0.0
        self._heading_cmd = course.start.yaw
        self._scans = 0
        self._advanced = 0.0  # time advanced by advance(), drive only
        self._collision: Collision | None = None
        self._mov_r = course.moving_radii()
        self._body = BodyClearance(course, self.robot.radius)
        touching, what = self._collides(self._state, 0.0)
        if touching:
            self._collision = Collision(0.0, self._state.x, self._state.y, what)

    # ------------------------------------------------------------------ state
    @property
    def time(self) -> float:
        """Simulated seconds since the start."""
        return self._scans * self.ring.scan_period + self._advanced

    @property
    def scans(self) -> int:
        """Scans simulated so far."""
        return self._scans

    @property
    def true_pose(self) -> Pose:
        return self._state.pose

    @property
    def speed(self) -> float:
        """True speed [m/s]."""
        return self._state.speed

    @property
    def odometry(self) -> Pose:
        """The pose the robot believes (equal to the true pose without drift)."""
        return self._state.pose if self.drift is None else self._odometry.pose

    @property
    def collision(self) -> Collision | None:
        """The first collision, if any; after it the robot stays stopped."""
        return self._collision

    @property
    def goal_distance(self) -> float:
        """Distance [m] from the robot centre to the goal."""
        return math.hypot(self.course.goal[0] - self._state.x, self.course.goal[1] - self._state.y)

    def command(self, speed_mps: float, heading_rad: float) -> None:
        """Set the drive command: speed [m/s] and map-frame steering direction [rad].

        The drive approaches it within its limits (:class:`RobotParams`); after a
        collision commands are ignored.
        """
        if not (math.isfinite(speed_mps) and math.isfinite(heading_rad)):
            raise ValueError(f"command must be finite, got speed={speed_mps}, heading={heading_rad}")
        self._speed_cmd = float(speed_mps)
        self._heading_cmd = float(heading_rad)

    def moving_positions(self, t: float) -> FloatArray:
        """Centres (k, 2) [m] of the moving objects at time t [s]."""
        return self.course.moving_positions(np.float64(t))

    def distance_to_obstacles(self, x: float, y: float) -> float:
        """Distance [m] from a point to the nearest static or moving obstacle surface, now."""
        d = float(self.course.static_distance([x], [y])[0])
        if self._mov_r.size:
            c = self.moving_positions(self.time)
            dm = np.hypot(c[:, 0] - x, c[:, 1] - y) - self._mov_r
            d = min(d, max(0.0, float(dm.min())))
        return d

    # ------------------------------------------------------------------ stepping
    def _name(self, who: int) -> str:
        if who >= 0:
            return obstacle_name(self.course.static_obstacles[who], who)
        if who == BOUNDS:
            return "bounds"
        q = -2 - who
        return obstacle_name(self.course.moving_objects[q], q)

    def _collides(self, state: DriveState, t: float) -> tuple[bool, str]:
        """Whether the robot's body at ``state`` touches anything at ``t`` [s], and what
        (named only on contact: naming is string work the clear steps need not pay)."""
        c, who = self._body.at(state.x, state.y, t)
        touching = c <= 0.0
        return touching, self._name(who) if touching else ""

    def advance(self, dt: float) -> None:
        """Advance the drive alone by ``dt`` [s]; no sensor fires.

        The stack's drive gateway steps its simulator this way at its own rate and
        publishes the true pose; the sonar gateway fires its sensors from those poses.
        Collisions are detected and located as in :meth:`step_scan`.
        """
        if not (math.isfinite(dt) and dt > 0):
            raise ValueError(f"dt must be a positive number of seconds, got {dt}")
        t0 = self.time
        if self._collision is None:
            moved, motion = step(self._state, self._speed_cmd, self._heading_cmd, self.robot, dt)
            states, motions = [self._state, moved], [motion]
            times = np.array([t0, t0 + dt])
            if self._collides(moved, t0 + dt)[0]:
                self._stop_at_contact(0, states, motions, times)
            self._state = states[-1]
            if self.drift is not None:
                self._odometry.update(motions)
        self._advanced += dt

    def step_scan(self) -> Scan:
        """Advance one scan period: fire every sensor at its instant while the robot moves."""
        t0 = self.time
        bounds = self._bounds
        times = t0 + bounds  # firing instants, then the scan's end
        n = self._order.size
        states = [self._state]
        motions: list[Motion] = []
        stopped = self._collision is not None
        state = self._state
        for j in range(n):
            if stopped:
                motions.append(Motion(0.0, 0.0))
            else:
                state, motion = step(
                    state, self._speed_cmd, self._heading_cmd, self.robot, float(bounds[j + 1] - bounds[j])
                )
                motions.append(motion)
            states.append(state)
        moving = self.course.moving_positions(times) if self._mov_r.size else None
        if not stopped:
            arr = np.array(states[1:], dtype=np.float64)
            clearance, _ = self._body.many(arr[:, 0], arr[:, 1], times[1:])
            hits = np.nonzero(clearance <= 0.0)[0]
            if hits.size:
                j = int(hits[0])
                self._stop_at_contact(j, states, motions, times)
        self._state = states[-1]
        fire = np.array(states[:n], dtype=np.float64)
        ox, oy, th = self.ring.sensor_poses(fire[:, 0], fire[:, 1], fire[:, 2], self._order)
        readings = self.sonar.measure(ox, oy, th, None if moving is None else moving[:n])
        if self.drift is None:
            odom = fire[:, :3]
        else:
            before = self._odometry.pose
            after = self._odometry.update(motions)
            odom = np.array([before, *after[:-1]], dtype=np.float64)
        self._scans += 1
        return Scan(
            t0=t0,
            sensor=self._order,
            t=times[:n],
            x=ox,
            y=oy,
            theta=th,
            range=readings.range,
            kind=readings.kind,
            robot_x=fire[:, 0],
            robot_y=fire[:, 1],
            robot_yaw=fire[:, 2],
            odom_x=odom[:, 0],
            odom_y=odom[:, 1],
            odom_yaw=odom[:, 2],
            ring=self.ring,
        )

    def _stop_at_contact(
        self, j: int, states: list[DriveState], motions: list[Motion], times: FloatArray
    ) -> None:
        """Step j (states[j] -> states[j + 1]) ends in contact: find the first touch, stop there."""
        before = states[j]
        dt = float(times[j + 1] - times[j])
        lo, hi = 0.0, 1.0
        touching, what = self._collides(before, float(times[j]))
        if touching:  # something moved into the robot right at the step's start
            hi = 0.0
        else:
            end = states[j + 1]  # in contact: the caller found it so
            what = self._name(self._body.at(end.x, end.y, float(times[j + 1]))[1])
            for _ in range(_BISECTIONS):
                mid = 0.5 * (lo + hi)
                s_mid, _ = step(before, self._speed_cmd, self._heading_cmd, self.robot, dt * mid)
                hit, what_mid = self._collides(s_mid, float(times[j]) + dt * mid)
                if hit:
                    hi, what = mid, what_mid
                else:
                    lo = mid
        contact, motion = step(before, self._speed_cmd, self._heading_cmd, self.robot, dt * lo)
        contact = DriveState(contact.x, contact.y, contact.heading, 0.0)
        self._collision = Collision(float(times[j]) + dt * hi, contact.x, contact.y, what)
        for k in range(j + 1, len(states)):
            states[k] = contact
        motions[j] = motion
        for k in range(j + 1, len(motions)):
            motions[k] = Motion(0.0, 0.0)
