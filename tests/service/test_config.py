"""``serve`` settings: TOML file < SCANSEG_* variables < flags; several sensors; zenoh config."""

from __future__ import annotations

import json
import os

import pytest
import zenoh

from scanseg.errors import ConfigError
from service import config
from service.cli.main import build_parser
from service.zenoh_config import (
    DEFAULT_ENDPOINT,
    SERVE_SHM_KEY,
    TX_QUEUE_BATCHES,
    TX_QUEUE_KEYS,
    ZenohSettings,
    build_config,
)


def parse(monkeypatch, argv, env=None):
    for k in [k for k in os.environ if k.startswith("SCANSEG_")]:
        monkeypatch.delenv(k)
    for k, v in (env or {}).items():
        monkeypatch.setenv(k, v)
    parser, _ = build_parser()
    return parser.parse_args(["serve", *argv])


TWO = """
allow_config_writes = true
log_format = "json"

[zenoh]
mode = "peer"
listen = ["tcp/127.0.0.1:7999"]

[[sensor]]
name = "front"
url = "tcp://10.0.0.1:2111"
frequency = 50
resolution = 0.5
step = 0.5

[[sensor]]
name = "rear"
url = "tcp://10.0.0.2"
prefix = "robot/rear"
dialect = "B"
method = "split"
"""


def write(tmp_path, text):
    p = tmp_path / "scanseg.toml"
    p.write_text(text)
    return str(p)


def test_defaults_from_flags_only(monkeypatch):
    s = config.resolve(parse(monkeypatch, ["--sensor", "tcp://1.2.3.4"]))
    (sensor,) = s.sensors
    assert sensor.name == "lms100" and sensor.prefix == "scanseg/lms100"
    assert sensor.url == "tcp://1.2.3.4" and sensor.step_deg == 1.0 and sensor.dialect == "auto"
    assert sensor.frequency_hz is None and sensor.resolution_deg is None
    assert sensor.watchdog_periods == config.DEFAULT_WATCHDOG_PERIODS
    assert not s.allow_config_writes and s.log_format == "text"
    assert s.zenoh.endpoints("serve") == ((DEFAULT_ENDPOINT,), ())


def test_two_sensors_from_a_file(monkeypatch, tmp_path):
    s = config.resolve(parse(monkeypatch, ["--config", write(tmp_path, TWO)]))
    front, rear = s.sensors
    assert (front.name, front.prefix, front.frequency_hz, front.step_deg) == (
        "front",
        "scanseg/front",
        50.0,
        0.5,
    )
    assert (rear.prefix, rear.dialect, rear.method) == ("robot/rear", "b", "split")
    assert s.allow_config_writes and s.log_format == "json"
    assert s.zenoh.listen == ("tcp/127.0.0.1:7999",)


def test_flag_beats_variable_beats_file(monkeypatch, tmp_path):
    path = write(tmp_path, TWO)
    env = {"SCANSEG_STEP": "1", "SCANSEG_LOG_FORMAT": "text", "SCANSEG_CONFIG": path}
    s = config.resolve(parse(monkeypatch, [], env))
    assert [x.step_deg for x in s.sensors] == [1.0, 1.0] and s.log_format == "text"
    s = config.resolve(parse(monkeypatch, ["--step", "0.5", "--log-format", "json"], env))
    assert [x.step_deg for x in s.sensors] == [0.5, 0.5] and s.log_format == "json"
    s = config.resolve(parse(monkeypatch, ["--listen", "tcp/127.0.0.1:1234"], env))
    assert s.zenoh.listen == ("tcp/127.0.0.1:1234",)
    s = config.resolve(parse(monkeypatch, [], {**env, "SCANSEG_ALLOW_CONFIG_WRITES": "0"}))
    assert not s.allow_config_writes


def test_sensor_flags_address_a_single_sensor(monkeypatch, tmp_path):
    one = write(tmp_path, '[[sensor]]\nname = "front"\nurl = "tcp://10.0.0.1"\nstep = 0.5\n')
    s = config.resolve(parse(monkeypatch, ["--config", one, "--sensor", "tcp://h", "--name", "x"]))
    (sensor,) = s.sensors
    assert (sensor.url, sensor.name, sensor.prefix, sensor.step_deg) == (
        "tcp://h",
        "x",
        "scanseg/x",
        0.5,
    )
    two = write(tmp_path, TWO)
    with pytest.raises(ConfigError, match="ambiguous"):
        config.resolve(parse(monkeypatch, ["--config", two, "--sensor", "tcp://h"]))


@pytest.mark.parametrize(
    "text, match",
    [
        ("[[sensor]]\nurl = 'tcp://a'\ncolour = 1\n", "unknown key"),
        ("[[sensor]]\nurl = 'tcp://a'\nfrequency = 30\n", "frequency"),
        ("[[sensor]]\nurl = 'tcp://a'\nstep = 'one'\n", "wrong type"),
        ("[[sensor]]\nurl = 'tcp://a'\nresolution = 0.5\nstep = 0.25\n", "finer"),
        ("[[sensor]]\nname = 'a/b'\nurl = 'tcp://a'\n", "sensor name"),
        ("[[sensor]]\nname = 'a'\n", "no url"),
        ("[[sensor]]\nurl = 'tcp://a'\n[[sensor]]\nurl = 'tcp://b'\n", "two sensors"),
        ("[zenoh]\nmode = 'mesh'\n[[sensor]]\nurl = 'tcp://a'\n", "mode"),
        ("nonsense = [", "invalid TOML"),
        ("[[sensor]]\nurl = 'tcp://a'\nwatchdog_periods = 1\n", "watchdog_periods"),
        ("[[sensor]]\nurl = 'tcp://a'\nqueue = 0\n", "queue"),
        ("[[sensor]]\nurl = 'tcp://a'\nqueue = 1.5\n", "wrong type"),
        ("", "no sensor"),
    ],
)
def test_bad_files_are_config_errors(monkeypatch, tmp_path, text, match):
    with pytest.raises(ConfigError, match=match):
        config.resolve(parse(monkeypatch, ["--config", write(tmp_path, text)]))


def test_watchdog_periods_pass_through(monkeypatch, tmp_path):
    path = write(tmp_path, "[[sensor]]\nurl = 'tcp://a'\nwatchdog_periods = 10\n")
    (s,) = config.resolve(parse(monkeypatch, ["--config", path])).sensors
    assert s.watchdog_periods == 10.0 and s.public()["watchdog_periods"] == 10.0


def test_queue_passes_through_to_the_pipeline(monkeypatch, tmp_path):
    path = write(tmp_path, "[[sensor]]\nurl = 'tcp://a'\nqueue = 4\n")
    (s,) = config.resolve(parse(monkeypatch, ["--config", path])).sensors
    assert s.queue == 4 and s.public()["queue"] == 4
    (d,) = config.resolve(parse(monkeypatch, ["--sensor", "tcp://a"])).sensors
    assert d.queue == config.DEFAULT_QUEUE == 8


def test_zenoh_config_path_is_relative_to_the_toml_file(monkeypatch, tmp_path):
    path = write(tmp_path, "[zenoh]\nconfig = 'z.json5'\n[[sensor]]\nurl = 'tcp://a'\n")
    monkeypatch.chdir("/")
    s = config.resolve(parse(monkeypatch, ["--config", path]))
    assert s.zenoh.file == str(tmp_path / "z.json5")


def test_missing_file(monkeypatch, tmp_path):
    with pytest.raises(ConfigError, match="no such file"):
        config.resolve(parse(monkeypatch, ["--config", str(tmp_path / "nope.toml")]))


def test_password_is_never_public():
    s = config.SensorSettings(url="tcp://u:secret@host", password="hunter2")
    assert "hunter2" not in repr(s) and "hunter2" not in json.dumps(s.public())
    assert "secret" not in json.dumps(s.public())


def test_zenoh_config_from_flags():
    c = build_config(ZenohSettings(connect=("tcp/127.0.0.1:1",)), "echo")
    assert json.loads(c.get_json("mode")) == "peer"
    assert json.loads(c.get_json("listen/endpoints")) == []
    assert json.loads(c.get_json("connect/endpoints")) == ["tcp/127.0.0.1:1"]
    assert json.loads(c.get_json("scouting/multicast/enabled")) is False
    assert json.loads(c.get_json("scouting/delay")) == 0
    c = build_config(ZenohSettings(), "serve")
    assert json.loads(c.get_json("listen/endpoints")) == [DEFAULT_ENDPOINT]
    c = build_config(ZenohSettings(), "echo")
    assert json.loads(c.get_json("connect/endpoints")) == [DEFAULT_ENDPOINT]


def test_serve_gets_deeper_transmit_queues_for_its_drop_publishers():
    queue = json.loads(build_config(ZenohSettings(), "serve").get_json("transport/link/tx/queue"))
    assert queue["size"]["data_high"] == queue["size"]["data"] == TX_QUEUE_BATCHES == 16
    assert queue["congestion_control"]["drop"]["wait_before_drop"] == 1000  # zenoh's, unchanged
    echo = json.loads(build_config(ZenohSettings(), "echo").get_json("transport/link/tx/queue"))
    assert echo["size"]["data_high"] == 2  # zenoh's default: echo publishes nothing
    mine = ZenohSettings(extra={"transport/link/tx/queue/size/data_high": 4})
    assert json.loads(build_config(mine, "serve").get_json(TX_QUEUE_KEYS[0])) == 4


def test_serve_sends_without_shared_memory_unless_told():
    assert json.loads(build_config(ZenohSettings(), "serve").get_json(SERVE_SHM_KEY)) is False
    assert json.loads(build_config(ZenohSettings(), "echo").get_json(SERVE_SHM_KEY)) is True
    mine = ZenohSettings(extra={SERVE_SHM_KEY: True})
    assert json.loads(build_config(mine, "serve").get_json(SERVE_SHM_KEY)) is True


def test_zenoh_config_file_is_used_as_is(tmp_path):
    p = tmp_path / "z.json5"
    p.write_text('{ mode: "client", connect: { endpoints: ["tcp/127.0.0.1:9"] }, /* c */ }')
    c = build_config(ZenohSettings(file=str(p)), "serve")
    assert isinstance(c, zenoh.Config)
    assert json.loads(c.get_json("mode")) == "client"
    assert json.loads(c.get_json("connect/endpoints")) == ["tcp/127.0.0.1:9"]
    with pytest.raises(ConfigError, match="cannot be combined"):
        build_config(ZenohSettings(file=str(p), listen=("tcp/127.0.0.1:1",)), "serve")
    with pytest.raises(ConfigError, match="no such file"):
        build_config(ZenohSettings(file=str(tmp_path / "none.json5")), "serve")


def test_zenoh_config_errors():
    with pytest.raises(ConfigError, match="needs --connect"):
        build_config(ZenohSettings(mode="client", connect=()), "serve")
    with pytest.raises(ConfigError, match="PROTO/ADDRESS"):
        build_config(ZenohSettings(listen=("127.0.0.1:7447",)), "serve")


def test_cpu_latency_from_file_variable_and_flag(monkeypatch, tmp_path):
    path = write(tmp_path, "cpu_latency_us = 100\n[[sensor]]\nurl = 'tcp://a'\n")
    assert config.resolve(parse(monkeypatch, ["--sensor", "tcp://a"])).cpu_latency_us is None
    assert config.resolve(parse(monkeypatch, ["--config", path])).cpu_latency_us == 100
    env = {"SCANSEG_CPU_LATENCY_US": "0"}
    assert config.resolve(parse(monkeypatch, ["--config", path], env)).cpu_latency_us == 0
    s = config.resolve(parse(monkeypatch, ["--config", path, "--cpu-latency-us", "7"], env))
    assert s.cpu_latency_us == 7


@pytest.mark.parametrize("value, match", [("-1", "0.."), ("'0'", "wrong type"), ("1.0", "wrong")])
def test_bad_cpu_latency_is_a_config_error(monkeypatch, tmp_path, value, match):
    path = write(tmp_path, f"cpu_latency_us = {value}\n[[sensor]]\nurl = 'tcp://a'\n")
    with pytest.raises(ConfigError, match=match):
        config.resolve(parse(monkeypatch, ["--config", path]))


def test_every_keyword_of_open_source_is_a_sensor_setting_of_the_same_name():
    import dataclasses
    import inspect

    from service.sources import open_source

    keywords = set(inspect.signature(open_source).parameters) - {"url"}
    assert keywords <= {f.name for f in dataclasses.fields(config.SensorSettings)}  # serve's opener
