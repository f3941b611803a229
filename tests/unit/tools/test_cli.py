"""The himm command line as a user meets it."""

from __future__ import annotations

import json
import subprocess
import sys

import pytest

from himm_services.cli import build_parser, main


def run_cli(*args: str) -> subprocess.CompletedProcess[str]:
    return subprocess.run(
        [sys.executable, "-m", "himm_services.cli", *args], capture_output=True, text=True, timeout=300
    )


def test_help_lists_the_subcommands() -> None:
    done = run_cli("--help")
    assert done.returncode == 0
    for command in ("bench",):
        assert command in done.stdout


def test_every_subcommand_has_help() -> None:
    parser = build_parser()
    sub_actions = [a for a in parser._subparsers._group_actions]  # noqa: SLF001 - argparse has no public API
    for action in sub_actions:
        for name, sub in action.choices.items():
            assert sub.format_help(), name


def test_bad_arguments_exit_non_zero_with_a_message() -> None:
    done = run_cli("bench", "mapper", "--readings", "-3")
    assert done.returncode == 2
    assert "expected a number >= 1" in done.stderr
    done = run_cli("no-such-command")
    assert done.returncode == 2 and "invalid choice" in done.stderr


def test_bench_mapper_prints_json_figures(capsys: pytest.CaptureFixture[str]) -> None:
    assert main(["bench", "mapper", "--json", "--readings", "20000", "--repeat", "1"]) == 0
    result = json.loads(capsys.readouterr().out)
    for key in (
        "batch_readings_per_s",
        "loop_readings_per_s",
        "batch_vs_loop",
        "scan_readings_per_s",
        "scan_vs_loop",
        "reference_readings_per_s",
        "speedup_vs_reference",
        "compile_s",
        "floors",
        "meets_floors",
    ):
        assert key in result
    assert result["reference_grid_identical"] is True and result["loop_grid_identical"] is True
    assert 0 < result["batch_vs_loop"] and 0 < result["scan_vs_loop"]
    assert result["batch_readings_per_s"] > result["reference_readings_per_s"]


def test_update_readme_with_a_bad_path_says_so_and_exits_2(tmp_path) -> None:
    done = run_cli(
        "bench",
        "mapper",
        "--readings",
        "2000",
        "--repeat",
        "1",
        "--update-readme",
        str(tmp_path / "missing.md"),
    )
    assert done.returncode == 2 and "cannot update" in done.stderr and "Traceback" not in done.stderr
    (tmp_path / "plain.md").write_text("no markers here\n")
    done = run_cli(
        "bench",
        "mapper",
        "--readings",
        "2000",
        "--repeat",
        "1",
        "--update-readme",
        str(tmp_path / "plain.md"),
    )
    assert done.returncode == 2 and "himm:bench-mapper" in done.stderr


@pytest.mark.parametrize(
    "command",
    [
        ["monitor", "--frames", "1"],
        ["record", "out.mcap", "--duration", "1"],
        ["foxglove", "--duration", "1"],
    ],
)
def test_an_unreachable_router_is_a_message_not_a_traceback(command: list[str], tmp_path) -> None:
    from conftest import free_port

    endpoint = f"tcp/127.0.0.1:{free_port()}"  # nothing listens there
    done = subprocess.run(
        [sys.executable, "-m", "himm_services.cli", *command, "--connect", endpoint],
        capture_output=True,
        text=True,
        timeout=120,
        cwd=tmp_path,
    )
    assert done.returncode == 2, done.stderr
    assert f"himm {command[0]}: cannot open a zenoh session (client mode, connect {endpoint})" in done.stderr
    assert "Traceback" not in done.stderr


def test_a_service_without_its_router_exits_with_a_log_line(tmp_path) -> None:
    import os

    from conftest import free_port

    env = {k: v for k, v in os.environ.items() if not k.startswith("HIMM_")}
    env |= {"HIMM_ZENOH_MODE": "client", "HIMM_ZENOH_CONNECT": f"tcp/127.0.0.1:{free_port()}"}
    done = subprocess.run(
        [sys.executable, "-m", "himm_services.cli", "service", "mapper"],
        capture_output=True,
        text=True,
        timeout=120,
        env=env,
    )
    assert done.returncode == 1 and "cannot open a zenoh session" in done.stderr
    assert "Traceback" not in done.stderr


def test_ports_and_output_files_are_checked_before_anything_runs(tmp_path) -> None:
    missing = tmp_path / "no-such-folder"
    cases = [
        (["up", "--http-port", "99999"], "expected a port 1..65535"),
        (["up", "--zenoh-port", "0"], "expected a number >= 1"),
        (["foxglove", "--port", "70000"], "expected a port 1..65535"),
        (["sim", "--course", "fig4", "--png", str(missing / "x.png")], "is not an existing folder"),
        (["render", "--course", "fig4", "--png", str(tmp_path)], "is a folder"),
        (["record", str(missing / "x.mcap"), "--duration", "1"], "is not an existing folder"),
        (["chaos", "--course", "nowhere"], "no such course"),
        (["chaos", "--minutes", "-1"], "expected a number > 0"),
    ]
    for argv, message in cases:
        done = run_cli(*argv)
        assert done.returncode == 2 and message in done.stderr, (argv, done.stderr)
        assert "Traceback" not in done.stderr, argv
    assert not missing.exists()  # nothing made where the user did not ask
    assert build_parser().parse_args(["foxglove", "--port", "0"]).port == 0  # 0: any free port


def test_results_read_as_lines_and_tables_not_python_reprs(capsys: pytest.CaptureFixture[str]) -> None:
    import argparse

    from himm_services.cli.common import emit, report

    emit({"a": 1, "b": {"c": [1, 2], "d": [{"e": 3, "f": {"g": 4}}]}}, as_json=False)
    assert capsys.readouterr().out == "a: 1\nb:\n  c: 1, 2\n  d:\n    - e: 3\n      f:\n        g: 4\n"
    args = argparse.Namespace(json=False, update_readme=None)
    assert report(args, {"x": {"y": 1}}, "s", lambda r: "| x |\n|---|\n| 1 |") == 0
    assert capsys.readouterr().out == "| x |\n|---|\n| 1 |\n"  # the README section: tables
    args.json = True
    report(args, {"x": {"y": 1}}, "s", lambda r: "table")
    assert json.loads(capsys.readouterr().out) == {"x": {"y": 1}}


def test_bench_scale_prints_json_figures_at_small_extents(
    tmp_path, capsys: pytest.CaptureFixture[str]
) -> None:
    readme = tmp_path / "README.md"
    readme.write_text("before\n<!-- himm:bench-scale -->\nold\n<!-- /himm:bench-scale -->\nafter\n")
    argv = [
        "bench",
        "scale",
        "--json",
        "--extents",
        "10,20",
        "--scans",
        "50",
        "--passes",
        "1",
        "--steps",
        "2",
    ]
    assert main([*argv, "--update-readme", str(readme)]) == 0
    result = json.loads(capsys.readouterr().out)
    assert [row["extent_m"] for row in result["rows"]] == [10.0, 20.0]
    for row in result["rows"]:
        assert row["scan_us"] > 0 and row["delta_us"] > 0 and row["region_ms"] > 0
        assert row["version_rows_added"] == 1  # a version with one changed tile: one tile row
        assert row["cells"] == round(row["extent_m"] / 0.1) ** 2
        for key in ("snapshot_s", "snapshot_bytes", "snapshot_messages", "replicate_s"):
            assert key in row
    assert set(result["floors_met"]) == {"delta_ratio", "version_one_tile", "replicate"}
    assert result["floors"]["version_one_tile_ms_max"] == 50.0
    text = readme.read_text()
    assert "10 x 10 m" in text and "old" not in text and text.endswith("after\n")
    done = run_cli("bench", "scale", "--extents", "0,x")
    assert done.returncode == 2 and "extents" in done.stderr
