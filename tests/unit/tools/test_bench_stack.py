"""The stack benchmark's own arithmetic: relay payloads, the services' share, the floors, the table."""

from __future__ import annotations

from himm_services.tools.bench import relay, stack


def test_a_relay_payload_carries_its_scan_number_at_the_size_asked() -> None:
    data = relay.payload(123456789, 1100)
    assert len(data) == 1100 and relay.number_of(data) == 123456789
    assert relay.number_of(data[:8] + bytes(292)) == 123456789  # what a relay republishes
    assert relay.number_of(b"short") is None


def test_the_services_share_is_what_the_bus_alone_does_not_explain() -> None:
    assert stack._share(4.0, 1.0) == 0.75
    assert stack._share(None, 1.0) is None and stack._share(2.0, None) is None


def figures(**changes: object) -> dict[str, object]:
    base: dict[str, object] = {
        "reaction_p99_ms_one_robot": 2.5,
        "max_realtime_robots": 30,
        "central_cores_per_robot": 0.009,
        "secured_p50_ratio": 1.0,
        "secured_p99_ratio": 1.0,
    }
    return base | changes


def test_the_fleet_floor_is_fifty_robots_or_the_central_cost_per_robot() -> None:
    assert stack._meets(figures())
    assert stack._meets(figures(central_cores_per_robot=0.02, max_realtime_robots=50))
    assert not stack._meets(figures(central_cores_per_robot=0.02))
    assert not stack._meets(figures(central_cores_per_robot=None))
    assert not stack._meets(figures(reaction_p99_ms_one_robot=3.5))


def step(robots: int, central: float | None, bus: dict[str, float] | None = None) -> dict[str, object]:
    out: dict[str, object] = {
        "robots": robots,
        "mode": "secured",
        "reaction_ms": {"p50": 2.0, "p99": 2.8, "samples": 250},
        "commands_share": 1.0,
        "scans_skipped": 0,
        "cpu_share": {"router": 0.01, "mapper": 0.01},
        "central_cores_per_robot": central,
        "probe_cpu_share": 0.01,
        "other_cpu_share": 0.0,
        "realtime": True,
    }
    if bus is not None:
        out["bus_alone"] = {"bus_alone_ms": bus}
    return out


def test_the_summary_takes_the_central_cost_at_the_largest_fleet_and_the_medians() -> None:
    ones = [step(1, 0.05), step(1, 0.04)]
    buses = [{"bus_alone_ms": {"p50": 0.5, "p99": 1.0}}, {"bus_alone_ms": {"p50": 0.7, "p99": 1.4}}]
    summary = stack._summary(ones, buses, [*ones, step(10, 0.012), step(20, 0.011)])
    assert summary["central_cores_per_robot"] == 0.011 and summary["central_cores_per_robot_at"] == 20
    assert summary["bus_p50"] == 0.6 and summary["p50"] == 2.0
    assert summary["services_share_p50"] == 0.7


def test_the_readme_table_shows_the_bus_alone_and_the_central_cost_per_robot() -> None:
    result = {
        "steps": [step(1, 0.05, {"p50": 0.6, "p99": 1.2}), step(20, 0.0112)],
        "floors": stack.FLOORS,
        "course": "cluttered",
        "window_s": 15.0,
        "repeats": 1,
        "machine": {"cpus": 2},
        "reaction_p50_ms_one_robot": 2.0,
        "reaction_p99_ms_one_robot": 2.8,
        "bus_alone_p50_ms": 0.6,
        "bus_alone_p99_ms": 1.2,
        "services_share_p50": 0.7,
        "services_share_p99": 0.571,
        "insecure_reaction_p50_ms_one_robot": 2.0,
        "insecure_reaction_p99_ms_one_robot": 2.8,
        "insecure_bus_alone_p50_ms": 0.5,
        "insecure_bus_alone_p99_ms": 1.0,
        "secured_p50_ratio": 1.0,
        "secured_p99_ratio": 1.0,
        "max_realtime_robots": 20,
        "insecure_max_realtime_robots": 20,
        "central_cores_per_robot": 0.0112,
        "central_cores_per_robot_at": 20,
        "meets_floors": False,
    }
    text = stack.readme_section(result)
    header, _, first, second = text.splitlines()[:4]
    assert "bus alone p50 / p99 [ms]" in header and "central cores per robot" in header
    assert "| 0.6 / 1.2 |" in first and "| 0.0500 |" in first
    assert "| 0.0112 |" in second
    assert "services' share 70% / 57%" in text and ">= 99% of the commands" in text
