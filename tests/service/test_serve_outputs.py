"""``scanseg serve`` with its optional outputs wired in: a ROS 2 node (rmw_zenoh conventions) on
the same zenoh session and a Foxglove websocket server."""

from __future__ import annotations

import re
import socket

import pytest
import zenoh

from scanseg.errors import ConfigError
from service import config

from .conftest import Collector
from .test_config import parse, write
from .test_serve import SYNTH, start_serve

pytest.importorskip("rosbags")
pytest.importorskip("foxglove")


def test_ros2_and_foxglove_outputs(procs, client_factory):
    p, ep = start_serve(procs, "--sensor", SYNTH, "--ros2", "--foxglove", "0")
    client = client_factory(ep)
    col = Collector()
    client.declare_subscriber("0/**", zenoh.handlers.Callback(col.on_sample))
    client.liveliness().declare_subscriber(
        "@ros2_lv/**", zenoh.handlers.Callback(col.on_alive), history=True
    )
    assert col.wait_for(lambda c: any(k.startswith("0/scan/") for k, _, _ in c.samples), 20)
    assert col.wait_for(lambda c: any(k.startswith("0/lines/") for k, _, _ in c.samples), 20)
    assert any("/NN/" in k for k, _ in col.alive) and any("/MP/" in k for k, _ in col.alive)
    p.terminate(timeout=2.0)
    _, err = p.close()
    m = re.search(r"Foxglove server on ws://127\.0\.0\.1:(\d+)", err)
    assert m, err
    assert "ROS 2 node scanseg publishes /scan and /lines" in err
    with pytest.raises(OSError):  # closed with the daemon
        socket.create_connection(("127.0.0.1", int(m.group(1))), timeout=1).close()


def test_output_tables(monkeypatch, tmp_path):
    one = write(
        tmp_path,
        '[[sensor]]\nurl = "tcp://a"\n[sensor.ros2]\nnode = "front"\n'
        "[sensor.foxglove]\nport = 9000\n",
    )
    (s,) = config.resolve(parse(monkeypatch, ["--config", one])).sensors
    assert s.ros2 == {"node": "front"} and s.foxglove == {"port": 9000}
    (s,) = config.resolve(parse(monkeypatch, ["--config", one, "--foxglove", "0"])).sensors
    assert s.foxglove == {"port": 0}
    two = write(tmp_path, '[ros2]\n[[sensor]]\nurl = "tcp://a"\n[[sensor]]\nurl = "tcp://b"\n')
    with pytest.raises(ConfigError, match="exactly one sensor"):
        config.resolve(parse(monkeypatch, ["--config", two]))
    bad = write(tmp_path, '[[sensor]]\nurl = "tcp://a"\n[sensor.ros2]\ncolour = 1\n')
    with pytest.raises(ConfigError, match="ros2"):
        config.resolve(parse(monkeypatch, ["--config", bad]))
    bad = write(tmp_path, '[[sensor]]\nurl = "tcp://a"\n[sensor.foxglove]\nport = -1\n')
    with pytest.raises(ConfigError, match="foxglove port"):
        config.resolve(parse(monkeypatch, ["--config", bad]))
