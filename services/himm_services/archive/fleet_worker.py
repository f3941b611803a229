""":class:`FleetWorker`: the bus side of the fleet board, on a thread and inbox of its own
so that the robots' states never queue behind (or ahead of) the map's deltas.

It subscribes to every robot's robot state (``drive/state``: the drive gateway's 5 Hz
summary of pose, speed, last command, watchdog and collision; the archive no longer
takes the 25 Hz odometry, the drive commands or the simulator's truth), goals and every
service's status; decodes them (malformed ones are dropped and counted,
``malformed_<topic>``); drops and counts (``fleet_key_mismatch``) a message whose robot
or service is not the one its key names; and hands the rest to the
:class:`~himm_services.archive.fleet.FleetBoard`.
"""

from __future__ import annotations

import logging
import threading
import time

from himm.wire import keys
from himm.wire.messages import ALL_ROBOTS, Goal, Message, RobotState, ServiceStatus
from himm_services.archive.fleet import FleetBoard
from himm_services.runtime.bus import Bus, Inbound, Inbox

log = logging.getLogger("himm.archive")

#: The worker wakes this often [s] and files what came meanwhile (the board's freshness
#: is counted in seconds: a robot state is stale after 2 s).
WAKE_PERIOD_S = 0.05
#: Items filed in one wake-up at most (the rest wait for the next one).
DRAIN_LIMIT = 4096

_TOPICS: dict[str, tuple[str, type[Message]]] = {
    # topic tag: (key of every robot, message class)
    "drive_state": (keys.drive_state_key(ALL_ROBOTS), RobotState),
    "goal": (keys.goal_key(ALL_ROBOTS), Goal),
    "goal_active": (keys.goal_active_key(ALL_ROBOTS), Goal),
    "status": (keys.status_key(ALL_ROBOTS, "*"), ServiceStatus),
}


class FleetWorker:
    """Feeds ``board`` from ``bus`` until :meth:`stop`."""

    def __init__(self, bus: Bus, board: FleetBoard, inbox_size: int = 4096) -> None:
        self.bus = bus
        self.board = board
        self.inbox: Inbox[Inbound] = Inbox(inbox_size)
        self._stop = threading.Event()
        self._thread: threading.Thread | None = None

    def start(self) -> None:
        for tag, (key, _) in _TOPICS.items():
            self.bus.subscribe(key, tag, self.inbox)
        self._thread = threading.Thread(target=self._run, name="archive-fleet", daemon=True)
        self._thread.start()

    def stop(self) -> None:
        self._stop.set()
        self.inbox.close()
        if self._thread is not None:
            self._thread.join(timeout=10.0)

    def _run(self) -> None:
        # Woken on a period, not per message: a fleet's states come one by one.
        while not self._stop.wait(WAKE_PERIOD_S):
            for item in self.inbox.drain(DRAIN_LIMIT):
                try:
                    self.handle(item, time.monotonic())
                except Exception:  # noqa: BLE001 - the worker must survive a bad message
                    self.bus.counters.add("worker_errors")
                    log.exception("archive fleet worker error")

    def handle(self, item: Inbound, now_s: float) -> None:
        """Decode one sample, check it names the robot (and service) its key does, file it."""
        cls = _TOPICS[item.topic][1]
        message = self.bus.decode(item, cls)
        if message is None:
            return
        try:
            parsed = keys.parse_key(item.key)
        except ValueError:
            parsed = None
        robot = getattr(message, "robot_id", None)
        service = getattr(message, "service", None)
        if parsed is None or parsed.robot != robot or (service is not None and parsed.service != service):
            self.bus.counters.add("fleet_key_mismatch")
            return
        board = self.board
        if isinstance(message, RobotState):
            board.on_robot_state(message, now_s)
        elif isinstance(message, Goal) and item.topic == "goal_active":
            board.on_active_goal(message, now_s)
        elif isinstance(message, Goal):
            board.on_goal(message, now_s)
        elif isinstance(message, ServiceStatus):
            board.on_status(message, now_s)
