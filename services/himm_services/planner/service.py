"""``himm service planner``: a local planner on a replica of the robot's grid, one command per scan.

Per robot it keeps a :class:`GridReplica` from the mapper's deltas (a snapshot at
start, after a gap or when the mapper restarts), the pose from odometry and the goal
from ``himm/{robot}/goal`` (the archive's ``POST /robots/{id}/goal`` publishes there).
For every delta (one per scan) it runs the same :class:`himm.planning.navigator.Navigator`
the in-process harness uses, around the planner ``HIMM_PLANNER`` names (any planner of
:mod:`himm.planning.registry`, plug-ins included), and publishes a :class:`DriveCommand`,
stamped with the scan's stamp so the reaction latency can be measured, and, for planners
that make one, the polar histogram for monitors (``histogram_hz``, 2 Hz). Deltas
and scans are handled on zenoh's network thread as they arrive (no hand-off to another
thread on the reaction path); goals, snapshots, the polar histograms and the periodic
replans of the global path on the service's own, the last two ``OFF_PATH_DELAY_S``
(5 ms) after the command they would have held up, once it has crossed to the drive. Odometry (25 Hz)
is not handled as it arrives: zenoh keeps the newest sample (a ring of one, no Python
per sample), and the planner takes it at every cycle and at every watch (20 Hz); a
sample it finds arrived after the previous take, which is the arrival the freshness
check assumes (never later than the truth, at most one take early). A planner that uses
raw readings gets the robot's sonar scans too. When odometry or map updates are older
than ``stale_after_s`` (300 ms), it commands zero speed.
"""

from __future__ import annotations

import math
import threading
import time
from dataclasses import dataclass

import numpy as np
from pydantic import Field, field_validator

from himm.mapping.grid import HistogramGrid
from himm.mapping.replica import DeltaOutcome, GridReplica
from himm.mapping.snapshots import Snapshot
from himm.planning.navigator import Navigator, NavigatorParams
from himm.planning.protocol import Command, Readings, RobotLimits
from himm.planning.registry import check_name, create_planner
from himm.sensing.poses import Pose
from himm.wire import keys
from himm.wire.messages import (
    DriveCommand,
    Goal,
    GridDelta,
    Odometry,
    PolarHistogram,
    SonarScan,
)
from himm_services.runtime.bus import Bus, Flow, Inbound, Inbox, Latest, TypedPublisher
from himm_services.runtime.process import Runtime, run_service
from himm_services.runtime.settings import HimmSettings
from himm_services.runtime.snapshot_fetch import fetch_snapshot


class PlannerSettings(HimmSettings):
    planner: str = Field("vfh+", description="local planner: a name in himm.planning.registry")
    v_max_mps: float = Field(0.78, gt=0, le=0.78, description="top speed [m/s]")
    global_path: bool = Field(True, description="follow an A* path on the robot's own map")
    stale_after_s: float = Field(0.30, gt=0, description="zero speed when inputs are older [s]")
    goal_x_m: float | None = Field(None, description="initial goal x [m] (else wait for a goal message)")
    goal_y_m: float | None = Field(None, description="initial goal y [m]")
    snapshot_retry_s: float = Field(0.5, gt=0, description="interval between snapshot queries [s]")
    histogram_hz: float = Field(
        2.0,
        ge=0,
        le=100,
        description="polar histograms for monitors, at most this often per robot [Hz] (0: none; "
        "one per cycle is 6.25 Hz): they are for people to look at, and each costs the planner "
        "and the router as much as a command",
    )
    snapshot_stall_s: float = Field(
        3.0,
        gt=0,
        description="a snapshot query without a whole snapshot after this long no longer holds back "
        "another one [s] (a query can hang until its 30 s timeout when its replies are lost)",
    )
    max_goal_distance_m: float = Field(
        1000.0, gt=0, le=1e6, description="goals farther from the robot are refused (dropped, counted) [m]"
    )

    @field_validator("planner")
    @classmethod
    def _known_planner(cls, name: str) -> str:
        return check_name(name)


@dataclass
class RobotPlan:
    robot: str
    replica: GridReplica
    navigator: Navigator
    cmd_pub: TypedPublisher[DriveCommand]
    hist_pub: TypedPublisher[PolarHistogram]
    goal_pub: TypedPublisher[Goal]
    odometry: Latest  # the newest odometry, kept by zenoh, taken once a cycle
    goal: tuple[float, float] | None = None
    goal_tolerance_m: float = 0.3
    goal_stamp_ns: int = 0
    readings: Readings | None = None  # the latest scan's, for planners that use them
    pose: Pose | None = None
    speed: float = 0.0
    heading: float = 0.0
    odom_at: float = -math.inf  # monotonic arrival of the pose's odometry (at the latest)
    odom_taken_at: float = -math.inf  # when the odometry was last taken
    odom_pending: Inbound | None = None  # the newest odometry taken, not yet decoded
    odom_pending_at: float = -math.inf  # its arrival (at the latest)
    histogram_at: float = -math.inf  # when the last polar histogram was published
    delta_at: float = -math.inf  # monotonic arrival of the newest applied delta
    snapshot_asked_at: float = -math.inf
    snapshot_fetching: bool = False  # a fetch thread is under way (a large map takes seconds)
    seq: int = 0
    stale: bool = True


class Planner:
    def __init__(self, settings: PlannerSettings, bus: Bus, inbox: Inbox[Inbound]) -> None:
        self.settings = settings
        self.bus = bus
        self.inbox = inbox
        self.snapshots: Inbox[Snapshot] = Inbox(maxlen=8)  # whole, from the fetch threads
        limits = RobotLimits(v_max=settings.v_max_mps)
        params = NavigatorParams(robot_radius=limits.radius, global_path=settings.global_path)
        self.robots: dict[str, RobotPlan] = {}
        for robot in settings.robots:
            plan = RobotPlan(
                robot,
                GridReplica(robot),
                Navigator(create_planner(settings.planner, limits), params),
                bus.publisher(keys.drive_cmd_key(robot), DriveCommand, Flow.COMMAND),
                bus.publisher(keys.vfh_histogram_key(robot), PolarHistogram, Flow.MAP),
                # Dropped rather than blocking (it is announced again every second): a
                # blocking put bound for a router whose link is down holds up the robot's
                # router, and the drive commands behind it, until the link times out.
                bus.publisher(keys.goal_active_key(robot), Goal, Flow.STATUS, "goal_active"),
                bus.latest(keys.odom_key(robot), "odometry"),
            )
            if settings.goal_x_m is not None and settings.goal_y_m is not None:
                plan.goal = (settings.goal_x_m, settings.goal_y_m)
                plan.goal_stamp_ns = time.time_ns()
            self.robots[robot] = plan
        self.started = time.monotonic()
        #: Robots whose global path is due, replanned on the service's thread after their
        #: command is out (never between a scan and its command).
        self.replans_due: set[str] = set()
        #: Robot -> the polar histogram to publish once the command is out, likewise:
        #: (stamp, the command's seq, the cycle's pose, its command).
        self.histograms_due: dict[str, tuple[int, int, Pose, Command]] = {}
        #: When the last command was put (monotonic [s]): the service's thread does the
        #: work that can wait (replans, histograms) OFF_PATH_DELAY_S after it.
        self.commanded_at = -math.inf
        #: Held while any input is handled: deltas, odometry and scans come on zenoh's
        #: thread (no hand-off on the reaction path), goals and snapshots on the service's.
        #: Reentrant: a put that zenoh delivers locally must not deadlock.
        self.lock = threading.RLock()

    # -------------------------------------------------------------- inputs
    def handle(self, inbound: Inbound) -> None:
        now = time.monotonic()
        if inbound.topic == "grid_delta":
            delta = self.bus.decode(inbound, GridDelta)
            if delta is not None and (plan := self._plan_for(delta.robot_id, inbound)) is not None:
                outcome = plan.replica.on_delta(delta)
                if outcome is DeltaOutcome.APPLIED:
                    plan.delta_at = now
                    self.take_odometry(plan, now)
                    self.update_pose(plan)
                    self.command(plan, delta.stamp_ns, now)
        elif inbound.topic == "odometry":
            self.on_odometry(inbound, now)
        elif inbound.topic == "goal":
            goal = self.bus.decode(inbound, Goal)
            if goal is not None and (plan := self._plan_for(goal.robot_id, inbound)) is not None:
                if self._too_far(plan, (goal.x_m, goal.y_m)):
                    self.bus.counters.add("goals_refused")  # and the robot keeps its goal
                else:
                    plan.goal = (goal.x_m, goal.y_m)
                    plan.goal_tolerance_m, plan.goal_stamp_ns = goal.tolerance_m, goal.stamp_ns
                    self.bus.counters.add("goals")
                    self.announce_goal(plan)
        elif inbound.topic == "sonar_scan":
            scan = self.bus.decode(inbound, SonarScan)
            if scan is not None and (plan := self._plan_for(scan.robot_id, inbound)) is not None:
                plan.readings = Readings(scan.x_m, scan.y_m, scan.theta_rad, scan.range_m)

    def on_odometry(self, inbound: Inbound, arrived_at: float) -> None:
        """The robot's pose and speed from an odometry sample that arrived at ``arrived_at``
        (monotonic [s])."""
        odom = self.bus.decode(inbound, Odometry)
        if odom is not None and (plan := self._plan_for(odom.robot_id, inbound)) is not None:
            if plan.pose is None:
                plan.heading = odom.yaw_rad
            plan.pose = Pose(odom.x_m, odom.y_m, odom.yaw_rad)
            plan.speed = odom.speed_mps
            plan.odom_at = max(plan.odom_at, arrived_at)

    def take_odometry(self, plan: RobotPlan, now: float) -> None:
        """Take the newest odometry zenoh kept for the robot, if one came since the last
        take; it arrived after that take, so that is the arrival the freshness check assumes
        (it never thinks the pose newer than it is). It is decoded when the pose is wanted
        (:meth:`update_pose`): taken at 20 Hz, it is needed once a delta."""
        sample = plan.odometry.take()
        if sample is not None:
            plan.odom_pending, plan.odom_pending_at = sample, plan.odom_taken_at
        plan.odom_taken_at = now

    def update_pose(self, plan: RobotPlan) -> None:
        """The robot's pose and speed from the newest odometry taken, if it is not in them yet."""
        if plan.odom_pending is not None:
            sample, plan.odom_pending = plan.odom_pending, None
            self.on_odometry(sample, plan.odom_pending_at)

    def replan(self) -> None:
        """The global paths that fell due in the last cycles (off the reaction path)."""
        while self.replans_due:
            plan = self.robots[self.replans_due.pop()]
            if plan.navigator.replan_wanted and plan.pose is not None and plan.goal is not None:
                grid = plan.replica.grid
                if grid is not None:
                    plan.navigator.replan(grid, plan.pose, plan.goal, time.monotonic() - self.started)

    def on_snapshot(self, snapshot: Snapshot) -> None:
        """Resync a replica from a whole snapshot (a late one must not take a synced map back)."""
        plan = self.robots.get(snapshot.robot_id)
        if plan is not None and plan.replica.offer_snapshot(snapshot):
            self.bus.counters.add("resyncs")

    def _too_far(self, plan: RobotPlan, goal: tuple[float, float]) -> bool:
        """A goal farther than ``max_goal_distance_m`` [m] from the robot: not a place it
        drives to (and an unbounded global search). Unknown until the pose is."""
        if plan.pose is None:
            return False
        return math.hypot(goal[0] - plan.pose.x, goal[1] - plan.pose.y) > self.settings.max_goal_distance_m

    def _plan_for(self, robot: str, inbound: Inbound) -> RobotPlan | None:
        plan = self.robots.get(robot)
        if plan is None or keys.robot_from_key(inbound.key) != robot:
            self.bus.counters.add("messages_not_served")
            return None
        return plan

    # -------------------------------------------------------------- outputs
    def command(self, plan: RobotPlan, stamp_ns: int, now: float) -> None:
        """Plan one cycle for a robot and publish its command and histogram."""
        grid = plan.replica.grid
        fresh = (
            now - plan.odom_at <= self.settings.stale_after_s
            and now - plan.delta_at <= self.settings.stale_after_s
        )
        if plan.goal is not None and self._too_far(plan, plan.goal):
            self.bus.counters.add("goals_refused")  # set before the pose was known
            plan.goal = None
        if grid is None or plan.pose is None or plan.goal is None or not fresh:
            self.publish(plan, stamp_ns, 0.0, plan.heading, "stale" if not fresh else "waiting")
            return
        # The measured steering direction (the odometry yaw), not the last command: they
        # differ while the drive is still turning (see himm.simulation.harness).
        # A periodic replan of the global path is left for after the command (replan()).
        navigator = plan.navigator
        command = navigator.step(
            grid,
            plan.pose,
            plan.goal,
            plan.pose.yaw,
            plan.speed,
            now - self.started,
            0.16,
            plan.readings,
            defer_replan=True,
        )
        if command.arrived:
            if plan.speed > 0:
                self.bus.counters.add("arrivals")
            self.publish(plan, stamp_ns, 0.0, plan.heading, "arrived")
        else:
            plan.heading = command.steer
            self.publish(plan, stamp_ns, command.speed, command.steer, plan.navigator.planner.name)
        if navigator.replan_wanted:
            self._defer()
            self.replans_due.add(plan.robot)
        if command.histogram is not None and self._histogram_due(plan, now):
            self._defer()
            self.histograms_due[plan.robot] = (stamp_ns, plan.seq, plan.pose, command)

    def _defer(self) -> None:
        """Wake the service's thread (it sleeps until a watch) for the work that can wait."""
        if not self.off_path_due():
            self.inbox.offer(_OFF_PATH_DUE)

    def off_path_due(self) -> bool:
        """Whether a histogram or a global path waits for the service's thread."""
        return bool(self.replans_due or self.histograms_due)

    def off_path(self) -> None:
        """The histograms and the global paths that fell due in the last cycles."""
        while self.histograms_due:
            robot, due = self.histograms_due.popitem()
            self.publish_histogram(self.robots[robot], *due)
        self.replan()

    def _histogram_due(self, plan: RobotPlan, now: float) -> bool:
        hz = self.settings.histogram_hz
        # a little slack, so that 6.25 Hz cycles give every histogram at 6.25 Hz or more
        if hz <= 0 or now - plan.histogram_at < 0.9 / hz:
            return False
        plan.histogram_at = now
        return True

    def announce_goal(self, plan: RobotPlan) -> None:
        """The goal the robot drives to, on ``goal/active`` (monitors and the archive show
        it; a goal the planner refused is not announced)."""
        if plan.goal is not None:
            x, y = plan.goal
            plan.goal_pub.put(Goal(plan.robot, plan.goal_stamp_ns, "map", x, y, plan.goal_tolerance_m))

    def publish_histogram(
        self, plan: RobotPlan, stamp_ns: int, seq: int, pose: Pose, command: Command
    ) -> None:
        """The polar histogram of the cycle that put command ``seq`` (from ``pose``, with
        ``command``) on ``vfh/histogram``, for monitors."""
        assert command.histogram is not None
        h = command.histogram.density
        plan.hist_pub.put(
            PolarHistogram(
                robot_id=plan.robot,
                seq=seq,
                stamp_ns=stamp_ns,
                frame_id="map",
                sector_rad=2 * math.pi / len(h),
                density=np.asarray(h, dtype=np.float32),
                threshold=float(command.histogram.threshold),
                target_rad=plan.navigator.target_direction(pose),
                steer_rad=command.steer,
                speed_mps=command.speed,
                blocked=command.blocked,
            )
        )

    def publish(self, plan: RobotPlan, stamp_ns: int, speed: float, heading: float, source: str) -> None:
        plan.seq += 1
        plan.stale = source == "stale"
        plan.cmd_pub.put(
            DriveCommand(
                robot_id=plan.robot,
                seq=plan.seq,
                stamp_ns=stamp_ns,
                speed_mps=speed,
                heading_rad=heading,
                source=source,
            )
        )
        self.commanded_at = time.monotonic()

    def watch(self) -> None:
        """Periodic duties: zero speed on stale inputs; snapshot queries for replicas that
        are stale or may be behind."""
        while (snapshot := self.snapshots.take(timeout=0)) is not None:
            self.on_snapshot(snapshot)
        now = time.monotonic()
        for plan in self.robots.values():
            # At every watch, not only when it looks stale: the arrival a take assumes is
            # the previous take, so takes must come often whatever the deltas do (deltas
            # 300 ms apart on a loaded machine would otherwise make every pose look stale).
            self.take_odometry(plan, now)
            if now - plan.odom_at > self.settings.stale_after_s / 2:  # a pose that will soon be stale
                self.update_pose(plan)
            stale = (
                now - plan.odom_at > self.settings.stale_after_s
                or now - plan.delta_at > self.settings.stale_after_s
            )
            if stale and plan.pose is not None and now - plan.delta_at > self.settings.stale_after_s / 3:
                self.publish(plan, time.time_ns(), 0.0, plan.heading, "stale")
            waited = now - plan.snapshot_asked_at
            if (
                plan.replica.wants_snapshot
                and waited > self.settings.snapshot_retry_s
                and (not plan.snapshot_fetching or waited > self.settings.snapshot_stall_s)
            ):
                if plan.snapshot_fetching:  # the last one stalls: ask again beside it
                    self.bus.counters.add("snapshot_queries_stalled")
                plan.snapshot_asked_at = now
                plan.snapshot_fetching = True
                self.bus.counters.add("snapshot_queries")
                threading.Thread(target=self._fetch_snapshot, args=(plan,), daemon=True).start()

    def _fetch_snapshot(self, plan: RobotPlan) -> None:
        # On a helper thread: a get blocks up to its timeout, the service thread must not.
        try:
            snapshot = fetch_snapshot(self.bus, plan.robot)
            if snapshot is not None:
                self.snapshots.offer(snapshot)
        except Exception:  # noqa: BLE001 - the session may be closing; the next watch retries
            self.bus.counters.add("snapshot_query_errors")
        finally:
            plan.snapshot_fetching = False


#: Put in the inbox (goals, snapshots) by a cycle that leaves a replan or a histogram
#: due: wakes the service's thread for the work that waits until the command is out.
_OFF_PATH_DUE = Inbound("off_path_due", "", b"", 0)
#: The work that can wait starts this long after the last command was put [s]: a replan
#: is 1-2 ms of CPU, and a histogram as much as a command; begun at once, they would take
#: a core from the router and the drive gateway while the command crosses to the drive.
OFF_PATH_DELAY_S = 0.005


def warm_up(settings: PlannerSettings) -> None:
    """One throwaway cycle (local planner and A* path) on a tiny grid, so that the compiled
    kernels are compiled or loaded from numba's cache now, not in the first real cycle."""
    limits = RobotLimits(v_max=settings.v_max_mps)
    navigator = Navigator(
        create_planner(settings.planner, limits),
        NavigatorParams(robot_radius=limits.radius, global_path=settings.global_path),
    )
    grid = HistogramGrid()
    grid.apply_delta([(20, 0)], [15])
    navigator.step(grid, Pose(0.05, 0.05, 0.0), (6.0, 0.05), 0.0, 0.5, 0.0, 0.16)


def serve(settings: PlannerSettings, runtime: Runtime) -> None:
    warm_up(settings)
    with Bus(settings, "planner") as bus:
        inbox: Inbox[Inbound] = Inbox(maxlen=4096)  # goals and snapshots: off the reaction path
        planner = Planner(settings, bus, inbox)
        no_backlog: list[object] = []

        def on_input(inbound: Inbound) -> None:  # deltas, odometry, scans: on zenoh's thread
            with planner.lock:
                runtime.timed(planner.handle, inbound, inbound.topic, bus.counters, no_backlog)

        for robot in settings.robots:
            bus.subscribe(keys.grid_delta_key(robot), "grid_delta", on_input)
            bus.subscribe(keys.goal_key(robot), "goal", inbox)
            if planner.robots[robot].navigator.planner.uses_readings:
                bus.subscribe(keys.sonar_scan_key(robot), "sonar_scan", on_input)
            bus.liveliness_token(robot)
        status = {r: bus.status_publisher(r) for r in settings.robots}
        next_watch = 0.0
        runtime.settled()
        while not runtime.stopping.is_set():
            # asleep until a goal, a snapshot or a due replan comes, or the next watch
            inbound = inbox.take(timeout=max(0.0, next_watch - time.monotonic()))
            if inbound is not None and inbound is not _OFF_PATH_DUE:
                with planner.lock:
                    runtime.timed(planner.handle, inbound, inbound.topic, bus.counters, inbox)
            if planner.off_path_due():  # woken for it, or at a watch (a lost wake-up)
                time.sleep(max(0.0, planner.commanded_at + OFF_PATH_DELAY_S - time.monotonic()))
                with planner.lock:
                    planner.off_path()
            if time.monotonic() >= next_watch:
                next_watch = time.monotonic() + 0.05
                with planner.lock:
                    planner.watch()
            if runtime.status_due(settings.status_period_s):
                bus.counters.set("inbox_dropped", inbox.dropped)
                for robot, publish in status.items():
                    plan = planner.robots[robot]
                    with planner.lock:
                        planner.announce_goal(plan)  # again once a second, for those who join later
                        state = "degraded" if plan.replica.needs_snapshot or plan.stale else "ok"
                        detail = f"replica {plan.replica.state.value}, goal {plan.goal}"
                    publish(state, detail)


def main(argv: list[str] | None = None) -> int:
    return run_service("planner", PlannerSettings, serve)


if __name__ == "__main__":
    raise SystemExit(main())
