"""``himm bench fleet`` run tiny (1 and 2 robots, short windows): each robot in a network
namespace of its own, the fleet's router and archive here; the figures are there and
say what they should (as root; it skips with the reason elsewhere)."""

from __future__ import annotations

import json
import subprocess
import sys

import pytest

from himm_services.mapper.service import COALESCED_PERIOD_S
from himm_services.tools.chaos.network import unavailable

pytestmark = pytest.mark.slow


def test_the_fleet_bench_measures_the_fleets_cost_per_robot(tmp_path) -> None:
    reason = unavailable()
    if reason is not None:
        pytest.skip(reason)
    readme = tmp_path / "README.md"
    readme.write_text("# x\n<!-- himm:bench-fleet -->\nold\n<!-- /himm:bench-fleet -->\n")
    done = subprocess.run(
        [
            sys.executable,
            "-m",
            "himm_services.cli",
            "bench",
            "fleet",
            "--robots",
            "1,2",
            "--window",
            "4",
            "--json",
        ]
        + ["--update-readme", str(readme)],
        capture_output=True,
        text=True,
        timeout=600,
    )
    assert done.returncode == 0, done.stderr
    result = json.loads(done.stdout)
    assert [s["robots"] for s in result["steps"]] == [1, 2]
    for step in result["steps"]:
        assert step["restarts"] == 0, step
        # every robot's coalesced grid deltas reach the archive (one a period each)
        assert step["deltas_per_s"] > 0.5 * step["robots"] / COALESCED_PERIOD_S, step
        # and cost the fleet's router and archive CPU (timed finer than a clock tick)
        assert step["fleet_router_cpu_share"] > 0 and step["archive_cpu_share"] > 0, step
        assert step["robot_router_cpu_share"] > 0, step
    slope = result["per_robot_slope"]
    assert slope["fleet_router_cpu_share"] is not None
    assert result["fleet_cores_per_robot"] == round(
        slope["fleet_router_cpu_share"] + slope["archive_cpu_share"], 4
    )
    assert result["meets_floor"] == (result["fleet_cores_per_robot"] <= result["floor_cores_per_robot"])
    text = readme.read_text()
    assert "old" not in text and "fleet router CPU" in text and "cores per robot on the fleet's side" in text
