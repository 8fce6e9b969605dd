"""``scanseg bench KIND [FILE] [--json]``: benchmarks that print real, measured numbers.

Each kind is a module of the harness (:mod:`harness`, outside the product packages) with
``add_arguments(parser)`` and ``run(args) -> int``; this module only dispatches.
"""

from __future__ import annotations

import argparse
import importlib
import signal
import threading
from typing import Any

NAME = "bench"
HELP = "benchmarks with real numbers (segment, decode, read, pipeline, driver, fuzz, soak, junk)"

#: kind -> module that implements it
KINDS: dict[str, str] = {
    "decode": "harness.bench.decode",
    "segment": "harness.bench.segment",
    "pipeline": "harness.bench.pipeline",
    "fuzz": "harness.fuzz",
    "soak": "harness.soak",
    "driver": "harness.bench.driver",
    "read": "harness.bench.read",
    "junk": "harness.bench.junk",
}


def add_arguments(parser: argparse.ArgumentParser) -> None:
    sub = parser.add_subparsers(dest="kind", metavar="KIND", required=True)
    for kind, module_name in KINDS.items():
        module = importlib.import_module(module_name)
        summary = module.__doc__.strip().splitlines()[0] if module.__doc__ else kind
        p = sub.add_parser(kind, help=summary)
        module.add_arguments(p)
        p.set_defaults(_bench=module)


def run(args: argparse.Namespace) -> int:
    """Run the kind; SIGTERM ends it like Ctrl-C (its ``finally`` blocks stop the fake sensors,
    daemons and publishers it started), so ``timeout`` or ``kill`` leaves no child behind."""
    if threading.current_thread() is not threading.main_thread():
        return int(args._bench.run(args) or 0)
    old = signal.signal(signal.SIGTERM, _interrupt)
    try:
        return int(args._bench.run(args) or 0)
    finally:
        signal.signal(signal.SIGTERM, old)


def _interrupt(signum: int, frame: Any) -> None:
    raise KeyboardInterrupt(f"signal {signum}")
