"""The archive's view of the fleet on a real stack: ``/robots/r1`` carries the pose, speed,
goal, path and drive state the bus carries, and ``/metrics`` every service's counters."""

from __future__ import annotations

import math
import signal
import time
from collections.abc import Callable
from typing import Any

import httpx
import pytest
from prometheus_client.parser import text_string_to_metric_families
from stack_support import Probe, post_goal, stack_config

from himm.simulation.course_files import load_course
from himm_services.tools.stack import START_ORDER
from himm_services.tools.up import Supervisor

pytestmark = pytest.mark.slow


@pytest.fixture
def stack(tmp_path):
    config = stack_config(tmp_path, course="pole")
    supervisor = Supervisor(config, services=START_ORDER, log_dir=tmp_path)
    supervisor.start()
    probe = Probe(config)
    yield supervisor, probe, f"http://127.0.0.1:{config.http_port}", config.token()
    probe.close()
    supervisor.stop()


def robot(api: str) -> dict[str, Any]:
    try:
        answer = httpx.get(f"{api}/robots/r1", timeout=5)
    except httpx.HTTPError:
        return {}
    return answer.json() if answer.status_code == 200 else {}


def until(predicate: Callable[[], Any], timeout: float) -> Any:
    """The first truthy value of ``predicate`` within ``timeout`` seconds (None if none)."""
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        if value := predicate():
            return value
        time.sleep(0.1)
    return None


def test_robots_carry_pose_speed_goal_path_and_drive_state(stack) -> None:
    supervisor, probe, api, token = stack
    # "driving" while commanded to move (a robot accelerating from a stand is at 0 m/s)
    driving = until(
        lambda: (r := robot(api)) and r["drive"]["state"] == "driving" and r["speed_mps"] > 0.1 and r, 60
    )
    assert driving, (robot(api), supervisor.events)
    truth = probe.latest_truth()
    assert truth is not None and driving["pose"]["frame_id"] == "odom"
    # The archive's pose is the robot state's (5 Hz): within 0.78 m/s * 0.5 s of the truth.
    assert math.dist((driving["pose"]["x_m"], driving["pose"]["y_m"]), (truth.x_m, truth.y_m)) < 0.5
    assert len(driving["path"]) >= 1 and driving["last_seen"]

    # The course's goal, set in the planner's settings: the planner announces it.
    course_goal = load_course("pole").goal
    announced = until(lambda: (g := robot(api).get("goal")) and g, 10)
    assert announced and (announced["x_m"], announced["y_m"]) == tuple(course_goal), robot(api)
    start = load_course("pole").start
    away = until(
        lambda: (r := robot(api)) and math.dist((r["pose"]["x_m"], r["pose"]["y_m"]), start[:2]) > 2, 60
    )
    assert away, robot(api)
    posted = post_goal(api, token, start[0], start[1])
    assert posted.status_code == 202, posted.text
    goal = until(lambda: (g := robot(api).get("goal")) and g["x_m"] == start[0] and g, 10)
    assert goal and goal["y_m"] == start[1] and goal["frame_id"] == "map"
    arrived = until(lambda: (r := robot(api)) and r["drive"]["state"] == "arrived" and r, 120)
    assert arrived, robot(api)
    assert math.dist((arrived["pose"]["x_m"], arrived["pose"]["y_m"]), start[:2]) < 0.5
    assert len(arrived["path"]) > 20  # there and back, a point per 5 cm

    # The planner stops (SIGSTOP): no more commands, the drive's watchdog stops the robot.
    planner = supervisor.children["planner"].process
    assert planner is not None
    planner.send_signal(signal.SIGSTOP)
    try:
        stopped = until(lambda: (r := robot(api)) and r["drive"]["state"] == "watchdog_stop" and r, 10)
        assert stopped, robot(api)
    finally:
        planner.send_signal(signal.SIGCONT)
    assert until(lambda: robot(api)["drive"]["state"] in ("arrived", "stopped", "driving"), 20), robot(api)

    listed = httpx.get(f"{api}/robots", timeout=5).json()["robots"]
    assert [r["robot_id"] for r in listed] == ["r1"] and listed[0]["drive"]["state"] != "no_data"


def test_metrics_expose_every_services_counters(stack) -> None:
    supervisor, probe, api, _ = stack

    def scrape() -> dict[str, dict[tuple[str, str], float]]:
        out: dict[str, dict[tuple[str, str], float]] = {}
        try:
            text = httpx.get(f"{api}/metrics", timeout=5).text
        except httpx.HTTPError:  # not up yet
            return out
        for family in text_string_to_metric_families(text):
            for sample in family.samples:
                if "service" in sample.labels and "robot" in sample.labels:
                    key = (sample.labels["service"], sample.labels["robot"])
                    out.setdefault(sample.name, {})[key] = sample.value
        return out

    want = {("mapper", "r1"), ("planner", "r1"), ("drive-gateway", "r1"), ("sonar-gateway", "r1")}

    def every_service_reports(m: dict[str, dict[tuple[str, str], float]]) -> bool:
        received = m.get("himm_received_odometry", {})
        return want <= set(m.get("himm_service_up", {})) and received.get(("planner", "r1"), 0) > 0

    metrics = until(lambda: (m := scrape()) and every_service_reports(m) and m, 60)
    assert metrics, scrape()
    assert ("archive", "*") in metrics["himm_service_up"]
    assert until(lambda: scrape().get("himm_received_sonar_scan", {}).get(("mapper", "r1"), 0) > 0, 30)
    assert metrics["himm_received_odometry"][("planner", "r1")] > 0
    assert until(lambda: all(scrape()["himm_service_up"].get(k) == 1.0 for k in want), 30), scrape()
    # The archive's fleet board reads the drive gateway's robot states, not the control loop's topics.
    assert until(lambda: scrape().get("himm_received_drive_state", {}).get(("archive", "*"), 0) > 0, 30)
    final = scrape()
    for topic in ("odometry", "drive_cmd", "sim_truth"):
        assert ("archive", "*") not in final.get(f"himm_received_{topic}", {}), topic
