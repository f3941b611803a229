"""``himm service drive-gateway``: drive commands in, odometry out.

Commands from ``himm/{robot}/drive/cmd`` go through a :class:`CommandLimiter` (speed
cap, acceleration and braking limits, a 300 ms watchdog that stops the robot when
commands stop) to the drive; the drive and its watchdog step at 50 Hz; odometry
(and the simulator's truth) is published at 25 Hz by default (at least 20). Every
backend also publishes a :class:`~himm.wire.messages.RobotState` on
``himm/{robot}/drive/state`` at ``state_hz`` (5 Hz by default): pose, speed, the last
command applied and its age, whether the watchdog holds the robot stopped, a collision
(the simulator's); fleet views read it instead of the control-loop topics.

Backends:

* ``sim``: each robot is a :class:`himm.simulation.simulator.Simulation` on the course, advanced
  in real time; it also publishes the true pose and collisions on
  ``himm/{robot}/sim/truth`` for the sonar gateway's simulator.
* ``serial``: a drive controller on a serial line speaking the protocol of
  :mod:`himm.wire.serial` (one robot per gateway).
* ``ros2``: a ROS 2 robot over DDS: its nav_msgs/Odometry in, geometry_msgs/Twist out on
  ``cmd_vel`` (one robot per gateway; :mod:`.ros2_backend`).
"""

from __future__ import annotations

from typing import Literal

from pydantic import Field

from himm_services.ros2.settings import RosLinkSettings
from himm_services.runtime.process import Runtime, run_service


class DriveSettings(RosLinkSettings):
    backend: Literal["sim", "serial", "ros2"] = Field(
        "sim",
        description="sim: the simulator; serial: a drive controller; ros2: a ROS 2 robot (cmd_vel, odom)",
    )
    course: str = Field("fig4", description="sim backend: course name, random:SEED or a YAML file")
    seed: int = Field(0, ge=0, description="sim backend: simulation seed")
    rate_hz: float = Field(50.0, ge=20.0, le=1000.0, description="drive and watchdog rate [Hz]")
    publish_hz: float = Field(25.0, ge=20.0, le=1000.0, description="odometry and truth rate [Hz]")
    state_hz: float = Field(
        5.0, ge=0.5, le=50.0, description="robot state summary rate (drive/state, for fleet views) [Hz]"
    )
    watchdog_s: float = Field(0.30, gt=0, description="stop when no command for this long [s]")
    max_speed_mps: float = Field(0.78, gt=0, description="speed cap [m/s]")
    max_accel_mps2: float = Field(0.5, gt=0, description="acceleration limit [m/s^2]")
    max_decel_mps2: float = Field(1.0, gt=0, description="braking limit [m/s^2]")
    serial_port: str = Field("", description="serial backend: device, e.g. /dev/ttyUSB0")
    serial_baud: int = Field(115200, gt=0, description="serial backend: baud rate")
    ros_odom_topic: str = Field(
        "/odom", pattern=r"^(/[A-Za-z_][A-Za-z0-9_]*)+$", description="ros2 backend: nav_msgs/Odometry in"
    )
    ros_cmd_vel_topic: str = Field(
        "/cmd_vel",
        pattern=r"^(/[A-Za-z_][A-Za-z0-9_]*)+$",
        description="ros2 backend: geometry_msgs/Twist out",
    )
    max_yaw_rate_radps: float = Field(
        2.094, gt=0, le=20, description="ros2 backend: largest yaw rate sent [rad/s] (120 deg/s)"
    )


def serve(settings: DriveSettings, runtime: Runtime) -> None:
    """Run the backend ``settings.backend`` names until the runtime stops."""
    if settings.backend == "serial":
        from himm_services.drive_gateway.serial_backend import serve_serial

        serve_serial(settings, runtime)
    elif settings.backend == "ros2":
        from himm_services.drive_gateway.ros2_backend import serve_ros2

        serve_ros2(settings, runtime)
    else:
        from himm_services.drive_gateway.simulated_backend import serve_sim

        serve_sim(settings, runtime)


def main(argv: list[str] | None = None) -> int:
    return run_service("drive-gateway", DriveSettings, serve)


if __name__ == "__main__":
    raise SystemExit(main())
