"""The bus layer between two real zenoh sessions on loopback."""

from __future__ import annotations

import threading
import time

import numpy as np
import zenoh

from himm.mapping.grid import HistogramGrid
from himm.mapping.snapshots import snapshot_chunks, snapshot_of
from himm.wire import keys
from himm.wire.messages import DriveCommand, GridSnapshot, ServiceStatus
from himm_services.runtime.bus import Bus, Flow, Inbound, Inbox, reply_many
from himm_services.runtime.settings import HimmSettings


def settings_pair(port: int) -> tuple[HimmSettings, HimmSettings]:
    listener = HimmSettings(zenoh_mode="peer", zenoh_listen=[f"tcp/127.0.0.1:{port}"], zenoh_insecure=True)
    client = HimmSettings(zenoh_mode="client", zenoh_connect=[f"tcp/127.0.0.1:{port}"])
    return listener, client


def wait_for(predicate, timeout: float = 5.0) -> bool:
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        if predicate():
            return True
        time.sleep(0.01)
    return False


def test_typed_messages_arrive_and_malformed_ones_are_counted(zenoh_port: int) -> None:
    a_settings, b_settings = settings_pair(zenoh_port)
    inbox: Inbox[Inbound] = Inbox()
    with Bus(a_settings, "planner") as a, Bus(b_settings, "drive-gateway") as b:
        a.subscribe(keys.drive_cmd_key("*"), "drive_cmd", inbox)
        pub = b.publisher(keys.drive_cmd_key("r1"), DriveCommand, Flow.COMMAND)
        raw = b.session.declare_publisher(keys.drive_cmd_key("r1"))
        time.sleep(0.3)  # let the subscription propagate (zenoh#495)
        pub.put(
            DriveCommand(robot_id="r1", seq=1, stamp_ns=5, speed_mps=0.5, heading_rad=0.25, source="test")
        )
        raw.put(b"\xc1 definitely not msgpack")
        assert wait_for(lambda: len(inbox) == 2)
        first, second = inbox.take(1.0), inbox.take(1.0)
        command = a.decode(first, DriveCommand)
        assert command is not None and command.speed_mps == 0.5 and first.key == "himm/r1/drive/cmd"
        assert a.decode(second, DriveCommand) is None
        assert a.counters.get("malformed_drive_cmd") == 1 and a.counters.get("received_drive_cmd") == 1
        assert b.counters.get("published_drive_cmd") == 1


def test_queries_are_answered_from_the_service_thread(zenoh_port: int) -> None:
    a_settings, b_settings = settings_pair(zenoh_port)
    queries: Inbox[zenoh.Query] = Inbox()
    grid = HistogramGrid.from_cells(np.array([[1, 2], [200, -70], [-1, 5]], np.int32), [7, 0, 15])
    chunks = snapshot_chunks(snapshot_of(grid, "r1", "m1", 4, 1), snapshot_id=1, tiles_per_chunk=1)
    with Bus(a_settings, "mapper") as mapper, Bus(b_settings, "planner") as planner:
        mapper.queryable(keys.grid_snapshot_key("*"), queries)

        def serve() -> None:
            query = queries.take(5.0)
            if query is not None:  # one reply per chunk, as the mapper answers
                reply_many(query, [(keys.grid_snapshot_key("r1"), chunk) for chunk in chunks])

        worker = threading.Thread(target=serve)
        worker.start()
        time.sleep(0.3)
        got = list(planner.get(keys.grid_snapshot_key("r1"), GridSnapshot, timeout=3.0))
        worker.join()
        assert len(got) == 3 and sorted(got, key=lambda c: c.chunk) == chunks


def test_status_and_liveliness(zenoh_port: int) -> None:
    a_settings, b_settings = settings_pair(zenoh_port)
    inbox: Inbox[Inbound] = Inbox()
    with Bus(a_settings, "monitor") as monitor, Bus(b_settings, "mapper") as mapper:
        monitor.subscribe("himm/*/status/*", "status", inbox)
        mapper.counters.add("scans", 3)
        publish = mapper.status_publisher("r1")
        mapper.liveliness_token("r1")
        time.sleep(0.3)
        publish("ok", "mapping")
        assert wait_for(lambda: len(inbox) == 1)
        status = monitor.decode(inbox.take(1.0), ServiceStatus)
        assert status is not None and status.state == "ok" and status.counters["scans"] == 3
        alive = [str(r.ok.key_expr) for r in monitor.session.liveliness().get("himm/*/alive/**", timeout=2.0)]
        assert alive == ["himm/r1/alive/mapper"]


def test_a_full_inbox_drops_the_oldest() -> None:
    inbox: Inbox[int] = Inbox(maxlen=2)
    for i in range(5):
        inbox.offer(i)
    assert inbox.dropped == 3 and inbox.take(0) == 3 and inbox.take(0) == 4 and inbox.take(0.01) is None


def test_an_inbox_is_bounded_in_bytes_too() -> None:
    inbox: Inbox[Inbound] = Inbox(maxlen=1000, max_bytes=10_000)
    for i in range(10):
        inbox.offer(Inbound("t", "k", bytes(3000), i))
    assert inbox.bytes <= 10_000 and len(inbox) == 3 and inbox.dropped == 7
    assert inbox.take(0).received_ns == 7 and inbox.bytes == 6000  # the newest are kept


def test_an_inbox_drains_the_oldest_up_to_a_limit_without_waiting() -> None:
    inbox: Inbox[Inbound] = Inbox(maxlen=100, max_bytes=10_000)
    for i in range(5):
        inbox.offer(Inbound("t", "k", bytes(1000), i))
    assert [item.received_ns for item in inbox.drain(3)] == [0, 1, 2] and inbox.bytes == 2000
    assert [item.received_ns for item in inbox.drain(10)] == [3, 4] and inbox.bytes == 0
    assert inbox.drain(10) == [] and len(inbox) == 0


def test_an_oversized_payload_is_dropped_before_it_is_copied(zenoh_port: int, monkeypatch) -> None:
    import himm_services.runtime.bus as bus_module

    monkeypatch.setattr(bus_module, "MAX_PAYLOAD_BYTES", 1000)
    a_settings, b_settings = settings_pair(zenoh_port)
    inbox: Inbox[Inbound] = Inbox()
    with Bus(a_settings, "mapper") as listener, Bus(b_settings, "planner") as talker:
        listener.subscribe("himm/r1/sonar/scan", "sonar_scan", inbox)
        time.sleep(0.3)
        talker._session().put("himm/r1/sonar/scan", bytes(5000))
        talker._session().put("himm/r1/sonar/scan", bytes(10))
        got = inbox.take(5.0)
        assert got is not None and len(got.payload) == 10
        assert listener.counters.get("oversized_sonar_scan") == 1


def test_closing_the_bus_says_stopping_once_on_every_status_key(zenoh_port: int) -> None:
    a_settings, b_settings = settings_pair(zenoh_port)
    inbox: Inbox[Inbound] = Inbox()
    with Bus(a_settings, "monitor") as watcher:
        watcher.subscribe("himm/*/status/*", "status", inbox)
        with Bus(b_settings, "mapper") as mapper:
            r1, r2 = mapper.status_publisher("r1"), mapper.status_publisher("r2")
            time.sleep(0.3)  # let the subscription propagate
            r1("ok", "mapping")
            r2("stopping", "said by the service itself")
        assert wait_for(lambda: len(inbox) >= 3)
        time.sleep(0.2)  # nothing more comes
        states = [
            (s.robot_id, s.state, s.detail)
            for s in (watcher.decode(i, ServiceStatus) for i in inbox_items(inbox))
        ]
    assert sorted(states) == [
        ("r1", "ok", "mapping"),
        ("r1", "stopping", ""),
        ("r2", "stopping", "said by the service itself"),
    ]


def inbox_items(inbox: Inbox[Inbound]) -> list[Inbound]:
    items = []
    while (item := inbox.take(0)) is not None:
        items.append(item)
    return items


def test_a_handler_runs_on_zenohs_thread_and_its_errors_are_counted(zenoh_port: int) -> None:
    a_settings, b_settings = settings_pair(zenoh_port)
    seen: list[tuple[str, int | None]] = []

    def handle(inbound: Inbound) -> None:
        seen.append((threading.current_thread().name, len(inbound.payload)))
        if inbound.payload == b"boom":
            raise RuntimeError("a bad message")

    with Bus(a_settings, "planner") as a, Bus(b_settings, "drive-gateway") as b:
        a.subscribe(keys.drive_cmd_key("*"), "drive_cmd", handle)
        raw = b.session.declare_publisher(keys.drive_cmd_key("r1"))
        time.sleep(0.3)  # let the subscription propagate (zenoh#495)
        raw.put(b"boom")
        raw.put(b"fine")
        assert wait_for(lambda: len(seen) == 2)
        assert [size for _, size in seen] == [4, 4]
        # not this thread, and not a Python thread of zenoh-python's own (``pyo3-closure``)
        assert all(name != threading.main_thread().name and "pyo3" not in name for name, _ in seen)
        assert a.counters.get("handler_errors_drive_cmd") == 1
