"""``himm chaos`` on a real stack (issue 14): two whole cycles of every fault, floors met."""

from __future__ import annotations

import json
import os
import subprocess
import sys

import pytest

from himm_services.tools.chaos.network import unavailable

pytestmark = pytest.mark.slow


@pytest.mark.timeout(1500)  # beyond the soak's own 1200 s: a loaded machine takes more than the default
def test_two_cycles_of_faults_meet_the_floors(tmp_path) -> None:
    env = {k: v for k, v in os.environ.items() if not k.startswith("HIMM_")}
    done = subprocess.run(
        [sys.executable, "-m", "himm_services.cli", "chaos", "--minutes", "0.1", "--cycles", "2", "--json"]
        + ["--work-dir", str(tmp_path)],
        capture_output=True,
        text=True,
        timeout=1200,
        env=env,
    )
    assert done.stdout, done.stderr[-3000:]
    result = json.loads(done.stdout)
    kinds = set(result["by_kind"])
    assert {"kill", "router-restart", "flood", "forged-deltas", "absurd-goals"} <= kinds
    if os.geteuid() == 0:  # as CI runs: the full disk and the network faults too
        assert {"full-disk", "link-down", "packet-loss"} <= kinds, result["skipped"]
    elif unavailable() is None:
        assert {"link-down", "packet-loss"} <= kinds
    assert result["cycles"] >= 2 and result["faults_injected"] == 2 * len(
        {(f["kind"], f["target"]) for f in result["faults"]}
    )
    assert result["collisions"] == 0, result
    assert result["versions"]["lost"] == 0 and result["versions"]["archived"] > 0, result["versions"]
    assert result["goal_reached_after_faults"], result["goals"]
    slow = {(f["kind"], f["target"]): f["back_s"] for f in result["faults"] if None in f["back_s"].values()}
    assert not slow, slow
    late = [
        f"{f['kind']} {f['target']} at {f['at_s']} s: {name} back after {back} s"
        for f in result["faults"]
        for name, back in f["back_s"].items()
        if back > 5.0
    ]
    assert result["slowest_back_s"] <= 5.0 and not late, "; ".join(late)
    assert all(g <= 50.0 for g in result["rss_growth_mb"].values()), result["rss_growth_mb"]
    absurd = next(f for f in result["faults"] if f["kind"] == "absurd-goals")
    assert absurd["rest_status"] == 422 and "x_m" in absurd["rest_reason"]
    assert result["passed"] and done.returncode == 0
