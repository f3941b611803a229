"""A flood of malformed messages costs no lasting memory (issue 14): RSS comes back."""

from __future__ import annotations

import time

import pytest
from stack_support import WRITERS, Probe, client_settings, stack_config

from himm_services.runtime.bus import Bus
from himm_services.tools.chaos.soak import rss_mb
from himm_services.tools.stack import START_ORDER
from himm_services.tools.up import Supervisor

pytestmark = pytest.mark.slow


def test_rss_is_back_within_50_mb_after_100k_malformed_messages(tmp_path) -> None:
    config = stack_config(tmp_path)
    supervisor = Supervisor(config, services=START_ORDER, log_dir=tmp_path)
    supervisor.start()
    probe = Probe(config)
    buses = {name: Bus(client_settings(config, name), f"flood-{name}") for name in set(WRITERS.values())}
    try:
        assert probe.wait_for(
            lambda: (t := probe.latest_truth()) is not None and t.speed_mps > 0.3, 90, supervisor
        ), "the robot never started"
        time.sleep(3.0)  # past the start-up allocations
        before = rss_mb(supervisor)
        for bus in buses.values():
            bus.__enter__()
        publishers = [buses[name]._session().declare_publisher(key) for key, name in WRITERS.items()]
        time.sleep(0.3)
        for i in range(100_000 // len(publishers)):
            for publisher in publishers:
                publisher.put(b"\x92\x01\x02" * (i % 50))
        for bus in buses.values():
            bus.close()
        assert probe.wait_for(lambda: probe.counter("mapper", "malformed_sonar_scan") > 100, 30, supervisor)
        # The archive's fleet board drops the garbage on drive/state, counted.
        assert probe.wait_for(
            lambda: probe.counter("archive", "malformed_drive_state", robot="*") > 100, 30, supervisor
        )
        time.sleep(5.0)  # the inboxes drain
        after = rss_mb(supervisor)
        growth = {name: round(after[name] - before[name], 1) for name in before}
        assert all(g <= 50.0 for g in growth.values()), growth
        assert all(child.restarts == 0 for child in supervisor.children.values()), supervisor.events
        truth = probe.latest_truth()
        assert truth is not None and not truth.collided
    finally:
        for bus in buses.values():
            bus.close()
        probe.close()
        supervisor.stop()
