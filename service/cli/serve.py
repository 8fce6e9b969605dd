"""``scanseg serve``: the daemon, sensor(s) -> segmentation -> zenoh.

Settings come from flags over ``SCANSEG_*`` variables over the TOML file of ``--config`` (see
:mod:`service.config`). All sensors share one zenoh session that listens on
``tcp/127.0.0.1:7447`` unless told otherwise. SIGTERM / SIGINT stop the sensors and close the
session within 2 s (exit status 0). A sensor whose source fails for good ends the daemon with
status 1 (systemd's ``Restart=on-failure`` then restarts it).
"""

from __future__ import annotations

import argparse
import gc
import logging
import signal
import sys
import threading
import time
from collections.abc import Callable
from typing import TYPE_CHECKING, Any

from scanseg.errors import ConfigError, ScansegError
from service import config as config_mod
from service import lines_packer, logs
from service.cpu_latency import CpuLatencyRequest
from service.pipeline import Pipeline
from service.publisher import ConfigStore, SensorPublisher
from service.sources import Source, open_source, parse_synthetic_url
from service.zenoh_config import add_zenoh_arguments, open_session

if TYPE_CHECKING:
    from segmenter import Segmenter

NAME = "serve"
HELP = "the daemon: sensor -> segmentation -> zenoh (scan, lines, status, config)"

log = logging.getLogger("scanseg.serve")

#: time allowed from the signal to the closed session (s)
STOP_BUDGET_S = 1.5


def add_arguments(parser: argparse.ArgumentParser) -> None:
    # every default is None: a value still None after parsing comes from the file (or default)
    parser.add_argument(
        "--sensor",
        metavar="URL",
        help="tcp://HOST[:PORT], serial://DEVICE?baudrate=N, a pyserial URL, or "
        "synthetic://SCENE?rate=HZ (a simulated sensor)",
    )
    parser.add_argument("--config", metavar="FILE", help="scanseg TOML settings")
    parser.add_argument("--name", help="sensor name; keys under scanseg/NAME")
    config_mod.add_frequency_argument(
        parser, default=None, help="scan frequency, Hz (written to the device only if it differs)"
    )
    config_mod.add_resolution_argument(
        parser, default=None, help="angular resolution, deg (written only if it differs)"
    )
    parser.add_argument("--step", type=float, metavar="DEG", help="output beam step (default 1)")
    parser.add_argument(
        "--dialect", choices=config_mod.DIALECTS, help="CoLa dialect (default auto)"
    )
    parser.add_argument("--method", help="segmentation method (default hybrid)")
    parser.add_argument(
        "--status-poll",
        type=float,
        metavar="S",
        help="s between device-status (STlms) polls while streaming, shown in the status "
        f"(default {config_mod.DEFAULT_STATUS_POLL_S:g}; 0: none)",
    )
    parser.add_argument(
        "--prewarm-ms",
        type=float,
        metavar="MS",
        help="decode a copy of a scan telegram MS before the next scan is due, so that the "
        f"real one finds the codec in the CPU caches (default {config_mod.DEFAULT_PREWARM_MS:g}: "
        "off; 0.5 measured best for one sensor a process)",
    )
    parser.add_argument(
        "--handoff",
        choices=config_mod.HANDOFFS,
        help="inline (default): the thread that reads the sensor segments and publishes; "
        "thread: a segmentation worker behind a latest-wins queue (--config: queue)",
    )
    add_zenoh_arguments(parser, "serve")
    parser.add_argument(
        "--allow-config-writes",
        action="store_true",
        default=None,
        help="accept writes on <prefix>/config (read-only by default)",
    )
    parser.add_argument(
        "--log-format", choices=config_mod.LOG_FORMATS, help="text (default) or json"
    )
    parser.add_argument(
        "--cpu-latency-us",
        type=int,
        metavar="US",
        help="while running, keep every CPU out of idle states slower to leave than US "
        "microseconds (Linux /dev/cpu_dma_latency; 0: CPUs poll, never sleep): lower, steadier "
        "latency for more power; machine-wide; off by default",
    )
    parser.add_argument(
        "--ros2",
        action="store_true",
        default=None,
        help="also publish /scan and /lines as a ROS 2 node (rmw_zenoh; the [ros2] extra)",
    )
    parser.add_argument(
        "--foxglove",
        type=int,
        nargs="?",
        const=config_mod.FOXGLOVE_DEFAULT_PORT,
        default=None,
        metavar="PORT",
        help=f"serve the Foxglove app on ws://127.0.0.1:PORT (default "
        f"{config_mod.FOXGLOVE_DEFAULT_PORT}; 0: any; the [foxglove] extra)",
    )


def make_segment(method: str) -> Segmenter:
    """The segmenter of ``method``; :class:`ConfigError` for an unknown one."""
    from segmenter import METHODS, make_segmenter

    if method not in METHODS:
        raise ConfigError(f"segmentation method {method!r}: use one of {', '.join(METHODS)}")
    return make_segmenter(method)


def _check_method(value: Any) -> str:
    if not isinstance(value, str):
        raise ConfigError("method must be a string")
    make_segment(value)
    return value


def _check_bool(value: Any) -> bool:
    if not isinstance(value, bool):
        raise ConfigError("publish_scans must be true or false")
    return value


def make_outputs(session: Any, sensor: config_mod.SensorSettings) -> list[Any]:
    """The optional outputs of ``sensor`` (ROS 2 over rmw_zenoh, a Foxglove server)."""
    outputs: list[Any] = []
    try:
        if sensor.ros2 is not None:
            from service.ros2 import Ros2Config, Ros2Output

            ros = Ros2Output(session, Ros2Config.from_mapping(sensor.ros2))
            outputs.append(ros)
            log.info(
                "sensor %s: ROS 2 node %s publishes %s and %s",
                sensor.name,
                ros.config.node,
                ros.config.resolved_scan_topic,
                ros.config.resolved_lines_topic,
            )
        if sensor.foxglove is not None:
            from service.foxglove import FoxgloveOutput

            fx = dict(sensor.foxglove)
            host = fx.pop("host", "127.0.0.1")
            port = fx.pop("port", config_mod.FOXGLOVE_DEFAULT_PORT)
            fox = FoxgloveOutput(host, port, name=sensor.name, **fx)
            outputs.append(fox)
            log.info("sensor %s: Foxglove server on ws://%s:%d", sensor.name, host, fox.port)
    except BaseException:
        for out in outputs:
            out.close()
        raise
    return outputs


def build_pipeline(
    session: Any,
    sensor: config_mod.SensorSettings,
    *,
    allow_config_writes: bool,
    on_exit: Callable[[Pipeline], None] | None = None,
    status_period: float = 1.0,
) -> Pipeline:
    """Declare one sensor's keys on ``session`` and make (not start) its pipeline."""
    segment = make_segment(sensor.method)
    from segmenter import warm  # lazy, as in make_segment

    # the kernel compiled (or loaded from numba's cache) now, before the sensor is asked for scans
    log.info("segmenter %s ready in %.2f s", sensor.method, warm((sensor.method,)))
    log.info("lines packer ready in %.2f s", lines_packer.warm())
    store = ConfigStore(
        sensor.public(), writable={"method": _check_method, "publish_scans": _check_bool}
    )
    publisher = SensorPublisher(
        session, sensor.prefix, store, allow_config_writes=allow_config_writes
    )

    def opener() -> Source:
        return open_source(
            sensor.url or "",
            dialect=sensor.dialect,
            frequency_hz=sensor.frequency_hz,
            resolution_deg=sensor.resolution_deg,
            step_deg=sensor.step_deg,
            password=sensor.password,
            watchdog_periods=sensor.watchdog_periods,
            status_poll_s=sensor.status_poll_s,
            prewarm_ms=sensor.prewarm_ms,
        )

    try:
        outputs = make_outputs(session, sensor)
    except BaseException:
        publisher.close()
        raise
    pipeline = Pipeline(
        sensor.name,
        opener,
        publisher,
        segment,
        publish_scans=sensor.publish_scans,
        status_period=status_period,
        on_exit=on_exit,
        outputs=outputs,
        mailbox_depth=sensor.queue,
        handoff=sensor.handoff,
    )

    def apply(changes: dict[str, Any]) -> None:
        if "method" in changes:
            warm((changes["method"],))  # compiled here, not in the worker's first scan
            pipeline.set_segment(make_segment(changes["method"]))
        if "publish_scans" in changes:
            pipeline.publish_scans = changes["publish_scans"]

    store.on_change(apply)
    return pipeline


def run(args: argparse.Namespace) -> int:
    settings = config_mod.resolve(args)
    # a 1 ms GIL switch interval (default 5 ms): the acquisition thread gets the GIL soon after
    # its telegram arrives even while the worker segments, so stamps and hand-offs are prompt
    sys.setswitchinterval(0.001)
    logs.configure(settings.log_format, debug=bool(getattr(args, "debug", False)))
    for s in settings.sensors:  # bad usage is reported before anything opens
        make_segment(s.method)
        if (s.url or "").startswith("synthetic:"):
            parse_synthetic_url(s.url or "")
    if settings.cpu_latency_us is None:
        return _serve(settings)
    with CpuLatencyRequest(settings.cpu_latency_us) as latency:
        log.info("holding a CPU idle exit-latency limit of %d us (%s)", latency.us, latency.path)
        return _serve(settings)


def _serve(settings: config_mod.ServeSettings) -> int:
    wake = threading.Event()
    signalled: list[int] = []

    def on_signal(signum: int, _frame: object) -> None:
        signalled.append(signum)
        wake.set()

    previous = {sig: signal.signal(sig, on_signal) for sig in (signal.SIGTERM, signal.SIGINT)}
    session = open_session(settings.zenoh, "serve")
    pipelines: list[Pipeline] = []
    try:
        log.info("zenoh session %s: %s", session.zid(), settings.zenoh.describe("serve"))
        for s in settings.sensors:
            p = build_pipeline(
                session,
                s,
                allow_config_writes=settings.allow_config_writes,
                on_exit=lambda _p: wake.set(),
            )
            pipelines.append(p)
            log.info(
                "sensor %s: %s -> %s/{scan,lines,status} (method %s, step %g deg)%s",
                s.name,
                config_mod.redact_url(s.url or ""),
                s.prefix,
                s.method,
                s.step_deg,
                ", config writes allowed" if settings.allow_config_writes else "",
            )
        # what start-up made (modules, zenoh, numpy) lives for good: a full collection would walk
        # it again and again (7-8 ms each, a late scan); frozen, it is left out (~0.02 ms)
        import driver.lms100  # noqa: F401  (imported by the sources later: freeze it too)

        gc.collect()
        gc.freeze()
        for p in pipelines:
            p.start()
        while not signalled:
            wake.wait(1.0)
            wake.clear()
            if any(p.failed for p in pipelines) or all(not p.running for p in pipelines):
                break
    finally:
        t0 = time.monotonic()
        for p in pipelines:
            p.request_stop()
        for p in pipelines:
            p.join(max(0.1, STOP_BUDGET_S - (time.monotonic() - t0)))
        session.close()
        for sig, handler in previous.items():
            signal.signal(sig, handler)
        log.info("stopped in %.0f ms", (time.monotonic() - t0) * 1e3)
    failed = [p for p in pipelines if p.failed]
    if failed and not signalled:
        names = "; ".join(f"sensor {p.name}: {p.error}" for p in failed)
        if all(isinstance(p.exception, ConfigError) for p in failed):
            raise ConfigError(names)
        raise ScansegError(names)
    return 0
