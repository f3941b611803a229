"""A ROS 2 robot as hardware: the gateways' ``ros2`` backends map and drive a simulated
ROS 2 robot (a separate DDS participant publishing sensor_msgs/Range and nav_msgs/Odometry
from himm's simulator and moving on the geometry_msgs/Twist it receives) through Fig. 4,
past the walking person, to the goal; when the planner is killed, a zero Twist arrives
within the watchdog's 300 ms."""

from __future__ import annotations

import math
import signal
import threading
import time

import pytest
from ros2_support import dds_env, new_domain, ros_node
from stack_support import Probe, stack_config

from himm.simulation.course_files import load_course
from himm_services.tools.ros2_robot import Ros2Robot
from himm_services.tools.stack import START_ORDER
from himm_services.tools.up import Supervisor

pytestmark = pytest.mark.slow

#: The bus and DDS between the watchdog's stop and the robot (two 20 ms drive ticks and a
#: loopback hop): the gateway itself reports its trip in ``watchdog_last_trip_ms`` (<= 300).
TRANSPORT_S = 0.05


@pytest.fixture
def stack(tmp_path):
    domain = new_domain()
    ros_node(domain)  # CYCLONEDDS_URI on the loopback, for this process and the stack's
    backend = {"HIMM_BACKEND": "ros2", **dds_env(domain)}
    config = stack_config(
        tmp_path, course="fig4", extra_env={"drive-gateway": backend, "sonar-gateway": backend}
    )
    robot = Ros2Robot("fig4", domain)
    runner = threading.Thread(target=robot.run, args=(120.0,), daemon=True)
    supervisor = Supervisor(config, services=START_ORDER, log_dir=tmp_path)
    supervisor.start()
    runner.start()
    probe = Probe(config)
    yield supervisor, probe, robot
    robot.stop.set()
    runner.join(timeout=10)
    probe.close()
    supervisor.stop()


def test_the_stack_maps_and_drives_a_ros2_robot_through_fig4(stack) -> None:
    supervisor, probe, robot = stack
    goal = load_course("fig4").goal
    sim = robot.sim
    reached = probe.wait_for(lambda: sim.goal_distance < 0.5 or sim.collision is not None, 120, supervisor)
    assert reached and sim.collision is None, (
        sim.collision,
        sim.true_pose,
        probe.statuses.get(("r1", "sonar-gateway")),
    )
    assert math.dist(sim.true_pose[:2], goal) < 0.5
    assert probe.counter("mapper", "readings_applied") > 1000  # the robot's Range readings, mapped
    assert probe.counter("sonar-gateway", "ranges_unknown_frame") == 0


def test_a_killed_planner_sends_a_zero_twist_within_300_ms(stack) -> None:
    supervisor, probe, robot = stack
    assert probe.wait_for(lambda: robot.sim.speed > 0.3, 60, supervisor), probe.statuses.get(
        ("r1", "drive-gateway")
    )
    supervisor.kill("planner", signal.SIGKILL)
    killed = time.monotonic()
    assert probe.wait_for(lambda: any(t > killed and v == 0 and w == 0 for t, v, w in robot.twists), 5)
    last_command = max(t for t, c in probe.commands if t <= killed + 0.05)
    zero = min(t for t, v, w in robot.twists if t > last_command and v == 0 and w == 0)
    assert zero - last_command <= 0.300 + TRANSPORT_S, zero - last_command
    assert probe.wait_for(lambda: 0 < probe.counter("drive-gateway", "watchdog_last_trip_ms") <= 300, 5)
    assert probe.wait_for(lambda: robot.sim.speed < 0.05, 5)
    # The gateway's robot state says so too: its watchdog holds the robot, the command ages.
    assert probe.wait_for(lambda: bool(probe.states) and probe.states[-1][1].watchdog_stopped, 5)
    stopped = probe.states[-1][1]
    assert stopped.frame_id == "odom" and stopped.command_seq > 0 and stopped.command_age_s > 0.3
    assert any(not s.watchdog_stopped and s.command_source for t, s in probe.states if t <= killed)
