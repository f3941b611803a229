"""``himm up``: the whole stack as local processes until Ctrl-C."""

from __future__ import annotations

import argparse
import os
import sys
from pathlib import Path

from himm_services.cli.common import (
    PLANNER_HELP,
    Subcommands,
    planner_name,
    port,
    positive_float,
    positive_int,
)


def add_parsers(commands: Subcommands) -> None:
    up = commands.add_parser("up", help="run the whole stack as local processes until Ctrl-C")
    up.add_argument("--course", default="fig4", help="simulated course (default fig4)")
    up.add_argument("--robots", type=positive_int, default=1, help="simulated robots r1..rN (default 1)")
    up.add_argument("--seed", type=int, default=0, help="simulation seed (default 0)")
    up.add_argument(
        "--planner", type=planner_name, default="vfh+", metavar="NAME", help=PLANNER_HELP + " (default vfh+)"
    )
    up.add_argument("--zenoh-port", type=port, default=7447, help="zenoh router port (default 7447)")
    up.add_argument("--http-port", type=port, default=8080, help="REST API port (default 8080)")
    up.add_argument(
        "--data-dir", type=Path, default=Path("var/archive"), help="archive storage (var/archive)"
    )
    up.add_argument(
        "--token",
        default=os.environ.get("HIMM_API_TOKEN"),
        help="bearer token for the REST API's writes (default $HIMM_API_TOKEN, else one made on "
        "first run and kept in DATA_DIR/security/api-token)",
    )
    up.add_argument(
        "--insecure",
        action="store_true",
        help="no TLS and no access control on the bus: anyone who reaches the port may drive the "
        "robot (a closed lab network only)",
    )
    up.add_argument(
        "--ros2",
        action="store_true",
        help="also serve the stack to ROS 2 over DDS (himm service ros2; domain $ROS_DOMAIN_ID, else 0)",
    )
    up.add_argument(
        "--backend",
        choices=("sim", "ros2"),
        default="sim",
        help="the robot: sim (the course, simulated; default) or ros2 (a ROS 2 robot on DDS: Range topics "
        "and /odom in, /cmd_vel out; goals from REST or RViz)",
    )
    up.add_argument(
        "--role",
        choices=("all", "robot", "fleet"),
        default="all",
        help="all: the whole stack here (default); robot: this robot's router, gateways, mapper and "
        "planner, its router meshed to the fleet's (--fleet); fleet: the fleet's router and archive, "
        "listening for robots (README: Deployment)",
    )
    up.add_argument(
        "--fleet",
        metavar="ENDPOINT",
        help="--role robot: the fleet's router, e.g. tls/fleet.lan:7447 (without it the robot runs alone)",
    )
    up.add_argument(
        "--robot-id",
        action="append",
        default=[],
        metavar="ID",
        help="--role robot: this robot's id (repeatable; default r1..rN from --robots)",
    )
    up.add_argument(
        "--listen",
        metavar="HOST",
        default=None,
        help="the router's address (default 127.0.0.1; --role fleet: 0.0.0.0, for the robots)",
    )
    up.add_argument(
        "--secrets",
        type=Path,
        default=None,
        help="the security folder (default DATA_DIR/security; a split role's: the folder himm secure "
        "split made for this machine)",
    )
    up.add_argument("--duration", type=positive_float, default=None, help="stop after this many seconds")
    up.set_defaults(handler=_up)


def _up(args: argparse.Namespace) -> int:
    from himm.simulation.course import CourseError
    from himm.simulation.course_files import load_course
    from himm_services.tools.stack import StackConfig
    from himm_services.tools.up import up

    try:
        load_course(args.course)
    except CourseError as exc:
        sys.stderr.write(f"himm up: {exc}\n")
        return 2
    if args.backend == "ros2" and args.robots != 1:
        sys.stderr.write("himm up: --backend ros2 drives one ROS 2 robot (r1); leave out --robots\n")
        return 2
    from himm.wire import keys

    if args.role != "robot" and (args.fleet or args.robot_id):
        sys.stderr.write("himm up: --fleet and --robot-id are for --role robot\n")
        return 2
    try:
        robot_names = tuple(keys.validate_robot_id(r) for r in args.robot_id)
    except ValueError as exc:
        sys.stderr.write(f"himm up: --robot-id: {exc}\n")
        return 2
    listen = args.listen or ("0.0.0.0" if args.role == "fleet" else "127.0.0.1")
    host = f"[{listen}]" if ":" in listen else listen
    config = StackConfig(
        course=args.course,
        robots=len(robot_names) or args.robots,
        robot_names=robot_names,
        seed=args.seed,
        zenoh_endpoint=f"tcp/{host}:{args.zenoh_port}",
        http_port=args.http_port,
        data_dir=str(args.data_dir),
        api_token=args.token,
        planner=args.planner,
        secure=not args.insecure,
        ros2=args.ros2,
        backend=args.backend,
        role=args.role,
        fleet_endpoint=args.fleet,
        secrets_dir=str(args.secrets) if args.secrets is not None else None,
    )
    if args.insecure:
        sys.stderr.write(
            "himm up: WARNING: --insecure: the bus has no TLS and no access control; anyone who "
            "reaches its port can read everything and drive the robot\n"
        )
    return up(config, duration=args.duration)
