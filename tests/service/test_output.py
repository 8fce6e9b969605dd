"""serve's make_outputs: the optional outputs from the config values, opened and closed together;
their extras' libraries are imported only when an output is built, and a missing one names its
extra."""

from __future__ import annotations

import subprocess
import sys
import time
from collections.abc import Callable

import numpy as np
import pytest
import zenoh

from driver.scan import Scan
from scanseg.errors import ConfigError
from service.cli.serve import make_outputs
from service.config import SensorSettings
from service.foxglove import FoxgloveOutput
from service.output import Output
from service.ros2 import Ros2Encoder, Ros2Output
from tests.service.helpers import make_test_scan


def _scan() -> Scan:  # what it holds is not asserted: the test counts the outputs' tokens
    return make_test_scan(ranges=np.full(271, 3.0, dtype=np.float32), intensities=False)


def _token_count(sub: zenoh.Session, want: int) -> int:
    deadline = time.monotonic() + 10
    n = -1
    while time.monotonic() < deadline:
        n = sum(1 for r in sub.liveliness().get("@ros2_lv/**", timeout=2.0) if r.ok)
        if n == want:
            break
        time.sleep(0.05)
    return n


def test_both_outputs_from_config_values(sessions: tuple[zenoh.Session, ...]) -> None:
    pub, sub = sessions
    sensor = SensorSettings(ros2={"frame_id": "front_laser", "domain": 2}, foxglove={"port": 0})
    outputs = make_outputs(pub, sensor)
    try:
        ros2, fox = outputs
        assert isinstance(ros2, Ros2Output) and isinstance(fox, FoxgloveOutput)
        assert all(isinstance(o, Output) for o in outputs)
        assert ros2.config.frame_id == "front_laser" and ros2.names.scan.key.startswith("2/scan/")
        assert fox.port > 0
        assert _token_count(sub, 3) == 3
        for seq in range(3):
            for out in outputs:
                out.publish(_scan(), [], seq)
    finally:
        for out in outputs:
            out.close()
    assert _token_count(sub, 0) == 0


def test_nothing_asked_nothing_opened(sessions: tuple[zenoh.Session, ...]) -> None:
    assert make_outputs(sessions[0], SensorSettings()) == []


@pytest.mark.parametrize(
    ("ros2", "foxglove", "match"),
    [
        ({"colour": 1}, None, "unknown"),
        ({}, {"prot": 1}, "unknown"),
        ({}, {"port": -1}, "port"),
    ],
)
def test_bad_values_leave_nothing_open(
    sessions: tuple[zenoh.Session, ...], ros2: object, foxglove: object, match: str
) -> None:
    pub, sub = sessions
    with pytest.raises(ConfigError, match=match):
        make_outputs(pub, SensorSettings(ros2=ros2, foxglove=foxglove))  # type: ignore[arg-type]
    assert _token_count(sub, 0) == 0


@pytest.mark.parametrize(
    ("module", "package"), [("service.foxglove", "foxglove"), ("service.ros2", "rosbags")]
)
def test_extra_library_is_imported_lazily(module: str, package: str) -> None:
    code = f"import sys, {module}; assert {package!r} not in sys.modules, 'eager import'"
    subprocess.run([sys.executable, "-c", code], check=True, timeout=60)


@pytest.mark.parametrize(
    ("absent", "needs_it", "extra"),
    [("foxglove", FoxgloveOutput, "foxglove"), ("rosbags.typesys", Ros2Encoder, "ros2")],
)
def test_missing_extra_is_named(
    monkeypatch: pytest.MonkeyPatch, absent: str, needs_it: Callable[[], object], extra: str
) -> None:
    monkeypatch.setitem(sys.modules, absent, None)  # what an absent package gives
    with pytest.raises(ConfigError, match=rf"scanseg\[{extra}\]"):
        needs_it()
