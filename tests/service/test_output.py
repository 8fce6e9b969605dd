"""open_outputs: the optional outputs from serve's config values, opened and closed together."""

from __future__ import annotations

import json
import math
import socket
import time
from collections.abc import Iterator

import numpy as np
import pytest
import zenoh

from driver.errors import ConfigError
from driver.scan import Scan
from service.foxglove import FoxgloveOutput
from service.output import Output, open_outputs
from service.ros2 import Ros2Output


def _config(listen: list[str], connect: list[str]) -> zenoh.Config:
    c = zenoh.Config()
    c.insert_json5("mode", json.dumps("peer"))
    c.insert_json5("listen/endpoints", json.dumps(listen))
    c.insert_json5("connect/endpoints", json.dumps(connect))
    c.insert_json5("scouting/multicast/enabled", json.dumps(False))
    c.insert_json5("scouting/delay", json.dumps(0))
    return c


@pytest.fixture
def sessions() -> Iterator[tuple[zenoh.Session, zenoh.Session]]:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        port = s.getsockname()[1]
    pub = zenoh.open(_config([f"tcp/127.0.0.1:{port}"], []))
    sub = zenoh.open(_config([], [f"tcp/127.0.0.1:{port}"]))
    try:
        yield pub, sub
    finally:
        sub.close()
        pub.close()


def _scan() -> Scan:
    return Scan(
        ranges=np.full(271, 3.0, dtype=np.float32),
        angle_min=-3 * math.pi / 4,
        angle_increment=math.radians(1.0),
        stamp=1_700_000_000.0,
        scan_time=1_700_000_000.0,
        time_increment=1 / 50 / 360,
        scan_period=0.02,
        device_time_us=0,
        scan_counter=0,
        telegram_counter=0,
    )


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
    outputs = open_outputs(pub, ros2={"frame_id": "front_laser", "domain": 2}, foxglove=0)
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
    assert open_outputs(sessions[0]) == []
    assert open_outputs(sessions[0], ros2=False, foxglove=False) == []


@pytest.mark.parametrize(
    ("ros2", "foxglove", "match"),
    [
        ({"colour": 1}, None, "unknown"),
        ("yes", None, "ros2 must be"),
        (True, "8765", "foxglove must be"),
        (True, {"prot": 1}, "unknown"),
        (True, -1, "port"),
    ],
)
def test_bad_values_leave_nothing_open(
    sessions: tuple[zenoh.Session, ...], ros2: object, foxglove: object, match: str
) -> None:
    pub, sub = sessions
    with pytest.raises(ConfigError, match=match):
        open_outputs(pub, ros2=ros2, foxglove=foxglove)  # type: ignore[arg-type]
    assert _token_count(sub, 0) == 0
