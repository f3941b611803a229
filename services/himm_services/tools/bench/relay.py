"""A relay of ``himm bench stack``'s bus-alone run: one process standing in for one
service on the reaction path, doing nothing but move bytes.

``python -m himm_services.tools.bench.relay ROLE OUT_BYTES`` with the service's own bus
settings in the environment (``HIMM_ZENOH_*``, its identity when the bus is secured):

* ``gateway``: every :data:`SCAN_PERIOD` [s] puts a scan-sized payload on robot r1's
  scan key (as the sonar gateway's flow, nice 5 like the simulated gateway);
* ``mapper``: republishes each scan as a delta-sized payload on the delta key;
* ``planner``: republishes each delta as a command-sized payload on the command key.

Each payload starts with the scan's number (8 bytes, little-endian) and is padded with
zeros to ``OUT_BYTES``; the relays copy the number through in zenoh's callback, as the
mapper and planner handle their inputs there, through the same :class:`Bus` (same QoS,
same security). So the reaction measured through them is the bus's share alone.
"""

from __future__ import annotations

import ctypes
import os
import signal
import sys
import threading

from himm.wire import keys
from himm.wire.messages import DriveCommand, GridDelta, SonarScan
from himm_services.runtime.bus import Bus, Flow, Inbound
from himm_services.runtime.settings import HimmSettings, load_settings

ROBOT = "r1"
SCAN_PERIOD = 0.160
#: role -> (key in or None, key out, schema of what it stands for, flow out)
ROLES = {
    "gateway": (None, keys.sonar_scan_key(ROBOT), SonarScan, Flow.SENSOR),
    "mapper": (keys.sonar_scan_key(ROBOT), keys.grid_delta_key(ROBOT), GridDelta, Flow.MAP),
    "planner": (keys.grid_delta_key(ROBOT), keys.drive_cmd_key(ROBOT), DriveCommand, Flow.COMMAND),
}
#: The service whose identity and ACL each role uses.
SERVICE = {"gateway": "sonar-gateway", "mapper": "mapper", "planner": "planner"}


def payload(number: int, size: int) -> bytes:
    """``number`` (8 bytes, little-endian) padded with zeros to ``size`` bytes."""
    return number.to_bytes(8, "little") + bytes(max(0, size - 8))


def number_of(data: bytes) -> int | None:
    """The scan number a relay payload starts with (None if it is too short)."""
    return int.from_bytes(data[:8], "little") if len(data) >= 8 else None


def relay(role: str, size: int, settings: HimmSettings, stop: threading.Event) -> None:
    """Run ``role`` (see the module docstring) until ``stop`` is set."""
    key_in, key_out, cls, flow = ROLES[role]
    with Bus(settings, SERVICE[role]) as bus:
        out = bus.payload_publisher(key_out, cls, flow)
        pad = bytes(max(0, size - 8))
        if key_in is not None:

            def forward(inbound: Inbound) -> None:  # on zenoh's thread, like the services
                out.put(inbound.payload[:8] + pad)

            bus.subscribe(key_in, "relay", forward)
            stop.wait()
            return
        number = 0
        while not stop.wait(SCAN_PERIOD):
            number += 1
            out.put(number.to_bytes(8, "little") + pad)


def main(argv: list[str] | None = None) -> int:
    args = sys.argv[1:] if argv is None else argv
    if len(args) != 2 or args[0] not in ROLES or not args[1].isdigit():
        sys.stderr.write(f"usage: relay {{{','.join(ROLES)}}} OUT_BYTES\n")
        return 2
    try:  # die with the benchmark (Linux: PR_SET_PDEATHSIG)
        ctypes.CDLL("libc.so.6", use_errno=True).prctl(1, signal.SIGTERM)
    except OSError:
        pass
    if args[0] == "gateway":
        os.nice(5)  # as himm up runs the simulated gateways
    stop = threading.Event()
    signal.signal(signal.SIGTERM, lambda *_: stop.set())
    signal.signal(signal.SIGINT, lambda *_: stop.set())
    relay(args[0], int(args[1]), load_settings(HimmSettings), stop)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
