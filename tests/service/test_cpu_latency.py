"""The PM QoS CPU latency request that ``serve --cpu-latency-us`` holds."""

from __future__ import annotations

import os
import struct

import pytest

from scanseg.errors import ConfigError
from service.cpu_latency import DEVICE, MAX_US, CpuLatencyRequest, current_limit_us

WRITABLE = os.access(DEVICE, os.W_OK)


def test_request_writes_a_little_endian_s32_and_holds_it_until_closed(tmp_path):
    path = tmp_path / "cpu_dma_latency"
    path.write_bytes(b"")
    req = CpuLatencyRequest(250, str(path))
    assert not req.held
    with req:
        assert req.held
        assert path.read_bytes() == struct.pack("<i", 250)
        assert current_limit_us(str(path)) == 250
        assert req.open() is req  # already open: nothing more written
        assert path.read_bytes() == struct.pack("<i", 250)
    assert not req.held
    req.close()  # idempotent


@pytest.mark.parametrize("us", [-1, MAX_US + 1, 1.5, True, "0"])
def test_bad_values_are_config_errors(us):
    with pytest.raises(ConfigError, match="cpu_latency_us"):
        CpuLatencyRequest(us)  # type: ignore[arg-type]


def test_a_missing_device_is_a_config_error_that_says_what_to_do(tmp_path):
    req = CpuLatencyRequest(0, str(tmp_path / "nope"))
    with pytest.raises(ConfigError, match=r"does not exist.*remove the setting"):
        req.open()
    assert not req.held
    assert current_limit_us(str(tmp_path / "nope")) is None


@pytest.mark.skipif(os.geteuid() == 0, reason="root may write any file")
def test_no_write_access_is_a_config_error_that_names_the_fix(tmp_path):
    path = tmp_path / "cpu_dma_latency"
    path.write_bytes(b"")
    path.chmod(0o400)
    with pytest.raises(ConfigError, match=r"no write access.*udev rule"):
        CpuLatencyRequest(0, str(path)).open()


@pytest.mark.skipif(not WRITABLE, reason=f"{DEVICE} is not writable here")
def test_the_kernel_applies_the_request_and_drops_it_on_close():
    before = current_limit_us()
    assert before is not None
    us = 1234  # harmless: only idle states slower than 1.2 ms to leave are kept out
    with CpuLatencyRequest(us):
        now = current_limit_us()
        assert now is not None and now <= us
    assert current_limit_us() == before
