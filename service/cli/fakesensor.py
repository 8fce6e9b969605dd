"""``scanseg fakesensor``: the LMS100 emulator on TCP (every port serves one device)."""

from __future__ import annotations

import argparse
import inspect
import logging
import signal
import sys
import threading
from typing import Any

from fakesensor import faults as faults_mod
from service import config as config_mod

NAME = "fakesensor"
HELP = "the LMS100 emulator: CoLa-A/B over TCP, synthetic scenes or replays, fault injection"

_FAULT_HELP = (
    "inject a fault (repeatable). KIND[:KEY=VALUE,...]: disconnect:after=N[,rst], "
    "stall:seconds=S[,after=N], garbage:every=N[,bytes=K], corrupt-checksum:every=N, "
    "slow-write:bytes_per_s=R, partial-writes[:max=K], refuse:seconds=S[,at=T], "
    "sfa:command=NAME[,code=C], drop:command=NAME, restart:after=N[,down=S], "
    "dialect:after=N,to=a|b, status:code=C[,after=N][,scans=K], "
    "late-first-scan:seconds=S[,after=N]; after/every/count count "
    "scans (see fakesensor/faults.py)"
)


#: the emulated device's timings: flag, default (s), help
_TIMINGS: tuple[tuple[str, float, str], ...] = (
    (
        "--warmup",
        0.0,
        "simulate a power-on: s from start to measuring (default 0: a device that has been "
        "on, measuring as soon as it listens; the real one takes up to 30 s)",
    ),
    ("--spinup", 0.0, "s from LMCstartmeas after LMCstopmeas to measuring (default 0)"),
    ("--respin", 3.0, "s of re-spin after a new frequency/resolution (real: ~30)"),
)


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.formatter_class = argparse.RawDescriptionHelpFormatter
    parser.epilog = "fault grammar:\n" + (faults_mod.__doc__ or "").split("Grammar::", 1)[-1]
    parser.add_argument("--host", default="127.0.0.1", help="address to bind (default 127.0.0.1)")
    parser.add_argument(
        "--port",
        type=int,
        action="append",
        help="port to listen on (repeatable; default 2111 and 2112; 0 = any free port)",
    )
    parser.add_argument(
        "--dialect", choices=("a", "b"), default="a", help="EIHstCola at power-up (default a)"
    )
    parser.add_argument(
        "--lenient", action="store_true", help="answer each request in its own dialect"
    )
    src = parser.add_mutually_exclusive_group()
    src.add_argument(
        "--scene",
        metavar="NAME",
        help="built-in scene (office, corridor, hall, lab; default office), a JSON map file or a "
        "ROS map_server occupancy grid (.yaml next to its .pgm)",
    )
    src.add_argument(
        "--replay",
        metavar="FILE",
        help="replay a capture's scans (raw CoLa, pcap/pcapng, sick_scan_xd json, recordings)",
    )
    parser.add_argument(
        "--pace",
        choices=("recorded", "frequency"),
        default="recorded",
        help="replay pacing: the recorded gaps or the configured frequency",
    )
    parser.add_argument("--pose", metavar="X,Y,DEG", help="sensor pose in the scene (m, m, deg)")
    parser.add_argument(
        "--walk", action="store_true", help="walk the scene's own poses, one pose per scan"
    )
    parser.add_argument(
        "--path",
        metavar="FILE",
        help="walk these waypoints (a text file, one 'x y [heading_deg]' a line, world frame, m)",
    )
    parser.add_argument(
        "--speed",
        type=float,
        metavar="M_PER_S",
        help="walking speed along --path / --walk (m/s; default 1)",
    )
    parser.add_argument(
        "--loop",
        choices=("bounce", "closed", "open"),
        default="bounce",
        help="at the end of --path: walk back, go on to the first waypoint, or stay",
    )
    parser.add_argument("--fault", action="append", default=[], metavar="SPEC", help=_FAULT_HELP)
    config_mod.add_frequency_argument(
        parser, default=50.0, help="scan frequency at power-up (Hz, default 50)"
    )
    config_mod.add_resolution_argument(
        parser, default=0.5, help="angular resolution at power-up (deg, default 0.5)"
    )
    parser.add_argument("--seed", type=int, default=0, help="seed of scene noise and faults")
    for flag, default, text in _TIMINGS:
        parser.add_argument(flag, type=float, default=default, metavar="SECONDS", help=text)
    parser.add_argument(
        "--mirror-phase",
        type=float,
        metavar="MS",
        help="scans start at monotonic times of MS + k periods (ms; the clock is the host's, so "
        "several fake sensors can be put in or out of phase); default: where the mirror came "
        "up to speed",
    )
    parser.add_argument(
        "--mirror-drift",
        type=float,
        default=0.0,
        metavar="PPM",
        help="each revolution of the mirror takes this much longer than the period (ppm, "
        "+-50000; default 0): sensors whose mirrors drift apart pass through every phase",
    )
    parser.add_argument(
        "--latency",
        action="store_true",
        help="answer after the real device's latencies (1.2-14 ms)",
    )
    parser.add_argument(
        "--realtime",
        action="store_true",
        help="run the scan clock thread with real-time priority (SCHED_FIFO, if permitted)",
    )
    config_mod.add_duration_argument(parser)


def build_source(args: argparse.Namespace) -> Any:
    from fakesensor.options import build_source as make

    # every keyword of build_source has a flag of the same name
    return make(**{k: getattr(args, k) for k in inspect.signature(make).parameters})


def run(args: argparse.Namespace) -> int:
    from fakesensor.server import FakeSensor

    ports = args.port if args.port else [2111, 2112]
    # the streamer thread must get the GIL at its deadline even while a reader or the ray
    # caster holds it: switch threads every 1 ms instead of every 5 ms (this process only)
    sys.setswitchinterval(0.001)
    sensor = FakeSensor(
        host=args.host,
        ports=ports,
        dialect=args.dialect,
        lenient=args.lenient,
        source=build_source(args),
        faults=faults_mod.parse_faults(args.fault),
        frequency=args.frequency,
        resolution=args.resolution,
        seed=args.seed,
        warmup=args.warmup,
        spinup=args.spinup,
        respin=args.respin,
        mirror_phase=None if args.mirror_phase is None else args.mirror_phase / 1000.0,
        mirror_drift=args.mirror_drift,
        latency=args.latency,
        realtime=args.realtime,
    )
    stop = threading.Event()

    def _stop(signum: int, frame: object) -> None:
        stop.set()

    old = signal.signal(signal.SIGTERM, _stop)
    with sensor:
        print(
            f"fakesensor: LMS100 on {args.host} port(s) {', '.join(map(str, sensor.ports))}, "
            f"CoLa-{args.dialect.upper()}{' (lenient)' if args.lenient else ''}",
            flush=True,
        )
        try:
            stop.wait(args.duration)
        except KeyboardInterrupt:
            pass
        finally:
            signal.signal(signal.SIGTERM, old)
        st = sensor.stats()
        logging.getLogger("fakesensor").info(
            "stopping: %d connections, %d commands, %d scans produced, %d sent",
            st.connections,
            st.commands,
            st.scans_produced,
            st.scans_sent,
        )
    return 0
