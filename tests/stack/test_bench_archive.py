"""``himm bench archive`` with tiny counts: it runs end to end and prints the documented shape."""

from __future__ import annotations

from himm_services.tools.bench import archive


def test_the_archive_benchmark_reports_latency_and_throughput_for_both_backends(postgres_url) -> None:
    result = archive.run(requests=16, cold=2, seconds=1, database_url=postgres_url)
    assert result["benchmark"] == "archive" and result["workload"]["map_cells"] == [1000, 1000]
    assert list(result["backends"]) == ["sqlite", "postgresql"]
    for backend, figures_of in result["backends"].items():
        assert figures_of["seed_s"] > 0 and figures_of["png_bytes"] == result["workload"]["png_bytes"]
        for scenario in ("png_cold", "png_cached", "region", "not_modified"):
            for clients in ("1", "8"):
                figures = figures_of[scenario][clients]
                assert set(figures) == {"requests", "p50_ms", "p99_ms", "requests_per_s"}, backend
                assert figures["requests"] > 0 and 0 < figures["p50_ms"] <= figures["p99_ms"]
                assert figures["requests_per_s"] > 0
        judged = {k for k in result["floors"] if not k.endswith("_vs_static")}
        assert judged <= set(result["measured"][backend])
    assert set(result["measured"]["sqlite"]) == set(result["floors"])
    assert isinstance(result["meets_floors"], bool)
    assert set(result["goals"]) <= set(result["floors"])
    static = result["static"]
    assert static["backend"] == "sqlite"
    if "skipped" in static:  # no nginx here: said so, and no ratio counts as met
        assert "nginx" in static["skipped"] and result["meets_floors"] is False
        assert result["measured"]["sqlite"]["png_cached_8_vs_static"] is None
    else:
        assert static["server"] and static["client"] and isinstance(static["client_bound"], bool)
        for case in ("png_cached", "region"):
            for clients in ("1", "8"):
                row = static[case][clients]
                for side in ("archive", "static"):
                    assert set(row[side]) == {
                        "requests",
                        "p50_ms",
                        "p99_ms",
                        "requests_per_s",
                        "cpu_us_per_request",
                    }
                assert isinstance(row["ratio"], float) and row["ratio"] > 0
                assert row["cpu_ratio"] is None or row["cpu_ratio"] > 0
                assert len(row["ratio_per_round"]) == archive.ROUNDS
            judged_ratio = None if static["client_bound"] else static[case]["8"]["ratio"]
            assert result["measured"]["sqlite"][f"{case}_8_vs_static"] == judged_ratio
    table = archive.readme_section(result)
    assert table.count("\n| 1000 x 1000 PNG") == 4 + (0 if "skipped" in static else 2)
    assert "SQLite p99 [ms]" in table and "PostgreSQL p99 [ms]" in table
    assert "p99 <= 100 ms" in table
    assert f"Floors met: {result['meets_floors']}." in table
    assert ("skipped" in table) == ("skipped" in static)


def test_a_backend_that_cannot_be_measured_is_skipped_with_the_reason(monkeypatch) -> None:
    from himm_services.tools import postgres_server

    monkeypatch.setattr(postgres_server, "find_binaries", lambda: None)
    result = archive.run(requests=4, cold=1, seconds=1, backends=("postgresql",))
    assert set(result["backends"]) == {"postgresql"}
    assert "no PostgreSQL server" in result["backends"]["postgresql"]["skipped"]
    assert result["meets_floors"] is False
    assert all(v is None for v in result["measured"]["postgresql"].values())
    assert "PostgreSQL: skipped (no PostgreSQL server" in archive.readme_section(result)


def test_the_cli_names_the_backends_it_knows() -> None:
    import subprocess
    import sys

    done = subprocess.run(
        [sys.executable, "-m", "himm_services.cli", "bench", "archive", "--backends", "sqlite,mysql"],
        capture_output=True,
        text=True,
        timeout=120,
    )
    assert done.returncode == 2 and "expected some of sqlite,postgresql" in done.stderr


def test_without_nginx_the_comparison_is_skipped_and_says_why(monkeypatch, tmp_path) -> None:
    monkeypatch.setattr(archive, "_nginx_path", lambda: None)
    out = archive._static_comparison("http://127.0.0.1:9", {}, 1, 1, tmp_path)
    assert set(out) == {"skipped"} and "nginx is not installed" in out["skipped"]
    assert "Python is no fair limit" in out["skipped"]
