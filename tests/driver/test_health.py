"""The device-status bytes: decoding, health, counting and the log lines a change makes."""

from __future__ import annotations

import logging

import pytest

from driver.health import STARTUP_SCANS, DeviceHealth, health_of, status_flags, status_word


@pytest.mark.parametrize(
    "status, word, flags",
    [
        ((0, 0), 0x0000, ()),
        ((1, 0), 0x0001, ("error",)),  # what a real LMS111 sends in its first scans
        ((2, 0), 0x0002, ("contamination_warning",)),
        ((4, 0), 0x0004, ("contamination_error",)),
        ((7, 0), 0x0007, ("error", "contamination_warning", "contamination_error")),
        ((0, 1), 0x0100, ("bit8",)),  # undocumented bits are named, not dropped
        ((0x0A, 0), 0x000A, ("contamination_warning", "bit3")),
    ],
)
def test_status_bytes_low_byte_first(status, word, flags):
    assert status_word(status) == word
    assert status_flags(status) == flags


def test_health_of_flags():
    assert health_of(()) == "ok"
    assert health_of(("error",)) == "error"
    assert health_of(("error",), startup=True) == "ok"
    assert health_of(("contamination_warning",)) == "warning"
    assert health_of(("error", "contamination_warning"), startup=True) == "warning"
    assert health_of(("contamination_error",), startup=True) == "error"
    assert health_of(("bit8",)) == "warning"


def _feed(h: DeviceHealth, statuses: list[tuple[int, int]], first: int = 0) -> None:
    for i, st in enumerate(statuses):
        h.update(st, first + i)


def test_start_up_error_bit_is_neither_counted_nor_warned(caplog):
    h = DeviceHealth()
    assert h.snapshot().health == "unknown"
    with caplog.at_level(logging.INFO, logger="driver.lms100"):
        _feed(h, [(1, 0)] * 7 + [(0, 0)] * 100)
    snap = h.snapshot()
    assert (snap.status, snap.flags, snap.health, snap.error_scans) == ((0, 0), (), "ok", 0)
    assert not caplog.records


def test_error_bit_after_start_up_is_an_error(caplog):
    h = DeviceHealth()
    with caplog.at_level(logging.INFO, logger="driver.lms100"):
        _feed(h, [(1, 0)] * (STARTUP_SCANS + 10))  # it never cleared
    snap = h.snapshot()
    assert snap.health == "error" and snap.error_scans == 10
    assert [r.levelno for r in caplog.records] == [logging.WARNING]
    assert "error (status 01 00)" in caplog.records[0].getMessage()


def test_contamination_is_warned_once_counted_and_cleared(caplog):
    h = DeviceHealth()
    _feed(h, [(0, 0)] * 60)
    with caplog.at_level(logging.INFO, logger="driver.lms100"):
        _feed(h, [(2, 0)] * 30 + [(6, 0)] * 5 + [(0, 0)] * 3, first=60)
    snap = h.snapshot()
    assert snap.health == "ok" and snap.flags == ()
    assert (snap.contamination_warning_scans, snap.contamination_error_scans) == (35, 5)
    levels = [(r.levelno, r.getMessage()) for r in caplog.records]
    assert [lv for lv, _ in levels] == [logging.WARNING, logging.WARNING, logging.INFO]
    assert "contamination_warning (status 02 00): clean the front screen" in levels[0][1]
    assert "contamination_warning, contamination_error (status 06 00)" in levels[1][1]
    assert levels[2][1] == "device status ok again"


def test_a_new_connection_starts_up_again():
    h = DeviceHealth()
    _feed(h, [(0, 0)] * 80)
    _feed(h, [(1, 0)] * 7 + [(0, 0)] * 5)  # reconnected: scan numbers from 0 again
    assert h.snapshot().error_scans == 0
