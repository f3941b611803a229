"""The gateways' serial backends end to end: pseudo-terminals play the robot's controllers.

The test is the hardware: a Simulation integrates the `$DRV` commands the drive gateway
sends, and the test writes what the controllers would, `$ODO` odometry and `$SON`
firings, back on the lines. The rest of the stack (router, mapper, planner) runs as
real processes; the robot must drive toward its goal.
"""

from __future__ import annotations

import math
import os
import select
import threading
import time
import tty

import pytest
from stack_support import Probe, stack_config

from himm.simulation.course_files import load_course
from himm.simulation.simulator import Simulation
from himm.wire.serial import (
    DriveSetpoint,
    OdometrySample,
    SerialProtocolError,
    SonarFiring,
    format_sentence,
    parse_sentence,
)
from himm_services.tools.up import Supervisor

pytestmark = pytest.mark.slow


class Controllers(threading.Thread):
    """Drive and sonar controllers on two pty masters, backed by a Simulation."""

    def __init__(self, drive_fd: int, sonar_fd: int) -> None:
        super().__init__(daemon=True)
        self.drive_fd, self.sonar_fd = drive_fd, sonar_fd
        self.sim = Simulation(load_course("fig4"), seed=1)
        self.stop = threading.Event()
        self.setpoints = 0
        self.moving_setpoints = 0
        self._buffer = b""

    def _read_setpoints(self) -> None:
        while select.select([self.drive_fd], [], [], 0)[0]:
            self._buffer += os.read(self.drive_fd, 4096)
        *lines, self._buffer = self._buffer.split(b"\n")
        for line in lines:
            try:
                sentence = parse_sentence(line)
            except SerialProtocolError:
                continue
            if isinstance(sentence, DriveSetpoint):
                self.setpoints += 1
                self.moving_setpoints += sentence.speed_mm_s > 0
                self.sim.command(sentence.speed_mm_s / 1000.0, sentence.heading_mrad / 1000.0)

    def run(self) -> None:
        period = self.sim.ring.scan_period
        next_at = time.monotonic()
        while not self.stop.is_set():
            self._read_setpoints()
            scan = self.sim.step_scan()
            odo, son = [], []
            for k in range(len(scan)):
                t_us = round(scan.t[k] * 1e6)
                odo.append(
                    format_sentence(
                        OdometrySample(
                            t_us,
                            round(scan.odom_x[k] * 1000),
                            round(scan.odom_y[k] * 1000),
                            round(scan.odom_yaw[k] * 1000),
                            round(self.sim.speed * 1000),
                        )
                    )
                )
                r = scan.range[k]
                son.append(
                    format_sentence(
                        SonarFiring(t_us, int(scan.sensor[k]), 0 if r >= 2.0 else round(r * 1000))
                    )
                )
            os.write(self.drive_fd, b"".join(odo))
            os.write(self.sonar_fd, b"".join(son))
            next_at += period
            time.sleep(max(0.0, next_at - time.monotonic()))


def open_pty() -> tuple[int, int, str]:
    """A pty: master fd (the test's end), slave fd and the slave's path (the gateway's end).

    The test keeps its slave fd open throughout: a pty master whose slave nobody holds
    open reads EIO, and the gateway opens the slave by name only once it has started.
    """
    master, slave = os.openpty()
    tty.setraw(master)
    tty.setraw(slave)
    return master, slave, os.ttyname(slave)


def test_serial_gateways_drive_the_robot_with_the_stack(tmp_path) -> None:
    drive_master, drive_slave, drive_path = open_pty()
    sonar_master, sonar_slave, sonar_path = open_pty()
    config = stack_config(
        tmp_path,
        extra_env={
            "drive-gateway": {"HIMM_BACKEND": "serial", "HIMM_SERIAL_PORT": drive_path},
            "sonar-gateway": {"HIMM_BACKEND": "serial", "HIMM_SERIAL_PORT": sonar_path},
        },
    )
    supervisor = Supervisor(
        config, services=("router", "mapper", "planner", "drive-gateway", "sonar-gateway")
    )
    controllers = Controllers(drive_master, sonar_master)
    supervisor.start()
    probe = Probe(config)
    try:
        # Play the hardware once both gateways have their lines open (they report status).
        gateways = {("r1", "drive-gateway"), ("r1", "sonar-gateway")}
        assert probe.wait_for(lambda: gateways <= set(probe.statuses), 60, supervisor), supervisor.events
        controllers.start()
        os.write(drive_master, b"$ODO,garbage*00\n")
        os.write(sonar_master, b"\x00\xffnoise\n")
        start = controllers.sim.true_pose
        start_away = math.hypot(start.x - 3.0, start.y - 9.0)

        def closer_by_2m() -> bool:
            pose = controllers.sim.true_pose
            return math.hypot(pose.x - 3.0, pose.y - 9.0) < start_away - 2.0

        assert probe.wait_for(closer_by_2m, 60, supervisor), (
            f"the robot did not drive: {controllers.sim.true_pose}, {controllers.setpoints} setpoints, "
            f"{supervisor.events}"
        )
        assert controllers.moving_setpoints > 0 and controllers.sim.collision is None
        # The serial drive gateway sums its robot up on drive/state too (5 Hz, odometry's pose).
        assert probe.wait_for(lambda: any(s.command_seq > 0 for _, s in probe.states), 10), probe.states[-3:]
        state = next(s for _, s in reversed(probe.states) if s.command_seq > 0)
        assert state.robot_id == "r1" and state.frame_id == "odom" and state.command_source
        assert not state.collided and state.command_age_s < 1.0
        assert probe.wait_for(lambda: probe.counter("mapper", "readings_applied") > 24 * 10, 10)
        assert probe.wait_for(
            lambda: (
                probe.counter("drive-gateway", "serial_bad_lines") >= 1
                and probe.counter("sonar-gateway", "serial_bad_lines") >= 1
            ),
            10,
        )
        assert all(child.restarts == 0 for child in supervisor.children.values()), supervisor.events
    finally:
        controllers.stop.set()
        controllers.join(timeout=2)
        probe.close()
        supervisor.stop()
        for fd in (drive_master, sonar_master, drive_slave, sonar_slave):
            os.close(fd)
