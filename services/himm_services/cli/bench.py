"""``himm bench mapper|sim|archive|stack|scale|fleet``: benchmarks that print their figures."""

from __future__ import annotations

import argparse

from himm_services.cli.common import (
    Subcommands,
    add_json,
    add_update_readme,
    emit,
    positive_float,
    positive_int,
    report,
)


def add_parsers(commands: Subcommands) -> None:
    bench = commands.add_parser("bench", help="benchmarks that print their figures (JSON with --json)")
    benches = bench.add_subparsers(dest="bench", metavar="BENCH", required=True)
    _add_mapper(benches)
    _add_sim(benches)
    _add_archive(benches)
    _add_stack(benches)
    _add_scale(benches)
    _add_fleet(benches)


def _add_mapper(benches: Subcommands) -> None:
    parser = benches.add_parser(
        "mapper", help="readings/s of the compiled HIMM kernel vs the plain-Python reference"
    )
    add_json(parser)
    parser.add_argument(
        "--readings",
        type=positive_int,
        default=1_000_000,
        help="readings in the batch workload (default 1000000)",
    )
    _add_repeat(parser)
    add_update_readme(parser, "also rewrite the benchmark table in this README.md")
    parser.set_defaults(handler=_bench_mapper)


def _add_sim(benches: Subcommands) -> None:
    parser = benches.add_parser(
        "sim", help="simulated sonar scans per second on fig4 and cluttered (floor: 1 ms per scan)"
    )
    add_json(parser)
    parser.add_argument("--scans", type=positive_int, default=2000, help="scans per run (default 2000)")
    _add_repeat(parser)
    parser.set_defaults(handler=_bench_sim)


def _add_repeat(parser: argparse.ArgumentParser) -> None:
    parser.add_argument(
        "--repeat", type=positive_int, default=5, help="runs per figure; the median is reported (default 5)"
    )


def _add_archive(benches: Subcommands) -> None:
    parser = benches.add_parser(
        "archive",
        help="REST latency/throughput of the map archive: PNG, region, 304 (1 and 8 clients), "
        "and its ratio to nginx serving the same bytes",
    )
    add_json(parser)
    parser.add_argument(
        "--requests", type=positive_int, default=400, help="requests per scenario and client count (400)"
    )
    parser.add_argument(
        "--cold", type=positive_int, default=40, help="first-render PNG requests per client count (40)"
    )
    parser.add_argument(
        "--seconds",
        type=positive_int,
        default=3,
        help="wrk's time per row of the comparison with a static file server (nginx) [s] (3)",
    )
    parser.add_argument(
        "--backends",
        type=_archive_backends,
        default=("sqlite", "postgresql"),
        help="storage backends to measure, in turn (default sqlite,postgresql)",
    )
    parser.add_argument(
        "--database-url",
        metavar="URL",
        help="an empty PostgreSQL database for the postgresql backend (default: a throwaway server of "
        "the PostgreSQL binaries installed here; skipped, with the reason, where there are none)",
    )
    add_update_readme(parser, "also rewrite the archive table in README.md")
    parser.set_defaults(handler=_bench_archive)


def _add_stack(benches: Subcommands) -> None:
    parser = benches.add_parser(
        "stack",
        help="reaction latency (and the bus alone), CPU per service and real-time fleet size of the stack",
    )
    add_json(parser)
    parser.add_argument(
        "--steps",
        type=_robot_steps,
        default=[1, 10, 20, 30, 40, 50],
        help="fleet sizes to try, increasing (default 1,10,20,30,40,50)",
    )
    parser.add_argument(
        "--window", type=positive_float, default=15.0, help="measurement window per step [s] (default 15)"
    )
    parser.add_argument(
        "--repeats",
        type=positive_int,
        default=5,
        help="one-robot runs per bus (secured, insecure), interleaved (default 5)",
    )
    add_update_readme(parser, "also rewrite the stack table in this README.md")
    parser.set_defaults(handler=_bench_stack)


def _add_scale(benches: Subcommands) -> None:
    parser = benches.add_parser(
        "scale",
        help="per-scan delta, version write, region read and snapshot cost at 10, 100 and 1000 m explored",
    )
    add_json(parser)
    parser.add_argument(
        "--extents",
        type=_extents,
        default=[10.0, 100.0, 1000.0],
        help="explored extents [m], comma-separated (default 10,100,1000)",
    )
    parser.add_argument(
        "--scans", type=positive_int, default=1000, help="scans per timed pass (default 1000)"
    )
    parser.add_argument("--passes", type=positive_int, default=5, help="timed passes; the median (default 5)")
    parser.add_argument(
        "--steps", type=positive_int, default=5, help="one-tile versions written per extent (default 5)"
    )
    add_update_readme(parser, "also rewrite the scale table in this README.md")
    parser.set_defaults(handler=_bench_scale)


def _extents(text: str) -> list[float]:
    try:
        extents = [float(part) for part in text.split(",")]
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected comma-separated metres, got {text!r}") from None
    if not extents or min(extents) < 1.0 or max(extents) > 2000.0:
        raise argparse.ArgumentTypeError(f"expected extents in 1..2000 m, got {text!r}")
    return extents


def _archive_backends(text: str) -> tuple[str, ...]:
    from himm_services.tools.bench.archive import BACKENDS as known  # only when the flag is given

    names = tuple(part.strip() for part in text.split(",") if part.strip())
    if not names or any(name not in known for name in names) or len(set(names)) != len(names):
        raise argparse.ArgumentTypeError(f"expected some of {','.join(known)}, got {text!r}")
    return names


def _add_fleet(benches: Subcommands) -> None:
    parser = benches.add_parser(
        "fleet",
        help="a split deployment (each robot's services in a network namespace of its own): the fleet "
        "router's and archive's CPU per robot (needs root)",
    )
    add_json(parser)
    parser.add_argument(
        "--robots",
        type=_robot_steps,
        default=[1, 5, 10],
        help="fleet sizes, increasing (default 1,5,10)",
    )
    parser.add_argument(
        "--window", type=positive_float, default=15.0, help="measurement window per size [s] (default 15)"
    )
    add_update_readme(parser, "also rewrite the fleet table in this README.md")
    parser.set_defaults(handler=_bench_fleet)


def _robot_steps(text: str) -> list[int]:
    try:
        steps = [int(part) for part in text.split(",")]
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected comma-separated whole numbers, got {text!r}") from None
    if not steps or min(steps) < 1 or steps != sorted(steps):
        raise argparse.ArgumentTypeError(f"expected increasing numbers >= 1, got {text!r}")
    return steps


def _bench_mapper(args: argparse.Namespace) -> int:
    from himm_services.tools.bench import mapper

    result = mapper.run(readings=args.readings, repeat=args.repeat)
    return report(args, result, "bench-mapper", mapper.readme_section)


def _bench_sim(args: argparse.Namespace) -> int:
    from himm_services.tools.bench import sim

    result = sim.run(scans=args.scans, repeat=args.repeat)
    emit(result, args.json)
    return 0


def _bench_archive(args: argparse.Namespace) -> int:
    from himm_services.tools.bench import archive

    result = archive.run(
        requests=args.requests,
        cold=args.cold,
        seconds=args.seconds,
        backends=args.backends,
        database_url=args.database_url,
    )
    return report(args, result, "bench-archive", archive.readme_section)


def _bench_stack(args: argparse.Namespace) -> int:
    from himm_services.tools.bench import stack

    result = stack.run(steps=tuple(args.steps), window=args.window, repeats=args.repeats)
    return report(args, result, "bench-stack", stack.readme_section)


def _bench_scale(args: argparse.Namespace) -> int:
    from himm_services.tools.bench import scale

    result = scale.run(extents=args.extents, scans=args.scans, passes=args.passes, steps=args.steps)
    return report(args, result, "bench-scale", scale.readme_section)


def _bench_fleet(args: argparse.Namespace) -> int:
    import sys

    from himm_services.tools.bench import fleet

    try:
        result = fleet.run(robots=tuple(args.robots), window=args.window)
    except RuntimeError as exc:
        sys.stderr.write(f"himm bench fleet: {exc}\n")
        return 2
    return report(args, result, "bench-fleet", fleet.readme_section)
