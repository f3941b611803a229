"""What the ``himm`` subcommands share: printing results, the generated README sections,
argument types and stopping on a signal (joining a bus: :mod:`~himm_services.cli.bus_access`)."""

from __future__ import annotations

import argparse
import json
import sys
from collections.abc import Callable
from pathlib import Path
from typing import Any, TypeAlias

Subcommands: TypeAlias = "argparse._SubParsersAction[argparse.ArgumentParser]"


def emit(result: dict[str, Any], as_json: bool) -> None:
    """Print a result as one JSON document, or as indented ``key: value`` lines."""
    if as_json:
        sys.stdout.write(json.dumps(result, indent=2) + "\n")
        return
    sys.stdout.write("".join(_lines(result, "")))


def _lines(value: object, indent: str) -> list[str]:
    """``value`` as readable lines: mappings as ``key: value``, nested ones indented;
    lists of plain values on one line, lists of mappings one item after the other."""
    out: list[str] = []
    if isinstance(value, dict):
        for key, item in value.items():
            if isinstance(item, dict) or (isinstance(item, list) and any(isinstance(i, dict) for i in item)):
                out.append(f"{indent}{key}:\n")
                out += _lines(item, indent + "  ")
            elif isinstance(item, list):
                out.append(f"{indent}{key}: {', '.join(str(i) for i in item)}\n")
            else:
                out.append(f"{indent}{key}: {item}\n")
    elif isinstance(value, list):
        for item in value:
            block = _lines(item, indent + "  ")
            if block:
                out.append(f"{indent}- {block[0].lstrip()}")
                out += block[1:]
    else:
        out.append(f"{indent}{value}\n")
    return out


def report(
    args: argparse.Namespace, result: dict[str, Any], section: str, render: Callable[[dict[str, Any]], str]
) -> int:
    """Print a benchmark's or evaluation's figures: the JSON document with --json, else its
    README section (tables and findings, for people); with --update-readme also rewrite
    that section (generated, never typed by hand)."""
    body = render(result)
    if args.json:
        emit(result, True)
    else:
        sys.stdout.write(body if body.endswith("\n") else body + "\n")
    return update_readme(args.update_readme, section, body) if args.update_readme else 0


def update_readme(readme: Path, section: str, body: str) -> int:
    """Rewrite one generated README section; a clear message (exit 2) if it cannot."""
    from himm_services.tools.readme import SectionMissing, replace_section

    try:
        replace_section(readme, section, body)
    except (OSError, SectionMissing) as exc:
        sys.stderr.write(f"himm: cannot update {readme}: {exc}\n")
        return 2
    return 0


def add_json(parser: argparse.ArgumentParser) -> None:
    """The ``--json`` switch: one JSON document instead of lines."""
    parser.add_argument("--json", action="store_true", help="print one JSON document")


def add_update_readme(parser: argparse.ArgumentParser, help_text: str) -> None:
    """The ``--update-readme README`` option of a command that writes a README section."""
    parser.add_argument("--update-readme", type=Path, metavar="README", help=help_text)


#: How --planner explains itself (the registry itself is imported only when a name is checked).
PLANNER_HELP = "local planner: vfh, vfh+, dwa or a plug-in's name (entry points 'himm.planners')"


def planner_name(text: str) -> str:
    """A planner's name in :mod:`himm.planning.registry`, checked when the arguments are parsed."""
    from himm.planning.registry import UnknownPlannerError, check_name, planner_names

    try:
        return check_name(text)
    except UnknownPlannerError:
        choices = ", ".join(repr(n) for n in planner_names())
        raise argparse.ArgumentTypeError(f"invalid choice: {text!r} (choose from {choices})") from None
    except ValueError as exc:  # installed, but broken
        raise argparse.ArgumentTypeError(str(exc)) from None


def planner_list(text: str) -> list[str]:
    """Comma-separated planner names, each checked as :func:`planner_name` does."""
    names = [planner_name(part.strip()) for part in text.split(",") if part.strip()]
    if not names:
        raise argparse.ArgumentTypeError("name at least one planner")
    return names


def positive_float(text: str) -> float:
    try:
        value = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected a number, got {text!r}") from None
    if not value > 0:
        raise argparse.ArgumentTypeError(f"expected a number > 0, got {value}")
    return value


def positive_int(text: str) -> int:
    return _whole_number(text, minimum=1)


def port(text: str) -> int:
    """A TCP port to listen on, 1..65535."""
    value = _whole_number(text, minimum=1)
    if value > 65535:
        raise argparse.ArgumentTypeError(f"expected a port 1..65535, got {value}")
    return value


def port_or_any(text: str) -> int:
    """A TCP port, or 0 for any free one."""
    return 0 if text.strip() == "0" else port(text)


def output_file(text: str) -> Path:
    """A file to write: its folder must exist (it is not made), and it is not a folder."""
    path = Path(text)
    if path.is_dir():
        raise argparse.ArgumentTypeError(f"{text} is a folder; expected a file name")
    if not path.parent.is_dir():
        raise argparse.ArgumentTypeError(f"{path.parent} is not an existing folder")
    return path


def count(text: str) -> int:
    """A whole number >= 0."""
    return _whole_number(text, minimum=0)


def _whole_number(text: str, minimum: int) -> int:
    try:
        value = int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected a whole number, got {text!r}") from None
    if value < minimum:
        raise argparse.ArgumentTypeError(f"expected a number >= {minimum}, got {value}")
    return value


def stop_on_signals():  # -> threading.Event
    """An event set by SIGINT (Ctrl-C) or SIGTERM, for commands that run until stopped."""
    import signal
    import threading

    stop = threading.Event()
    for signum in (signal.SIGINT, signal.SIGTERM):
        signal.signal(signum, lambda *_: stop.set())
    return stop
