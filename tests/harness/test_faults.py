"""The serve pipeline survives the fake sensor's faults, reconnects, says so in its status and
loses only the scans of the outage (see harness.faultmatrix; the full matrix is marked slow)."""

from __future__ import annotations

import pytest

from harness.faultmatrix import FAULTS, run_fault

QUICK = {"disconnect": 2.5, "garbage": 2.0, "stall-3s": 2.5, "restart": 3.5}


def check(name: str, duration: float) -> None:
    r = run_fault(name, duration)
    assert r.state == "streaming" and r.recovered, r
    assert r.spec is None or r.fired >= 1, r
    # nothing lost but the outages, the damaged telegrams and the counted mailbox drops
    # (+3 for the window edges)
    assert r.lost - max(r.outage_scans, r.corrupt_telegrams) - r.mailbox_drops <= 3, r
    if name.startswith(("disconnect", "stall", "restart", "refuse", "sfa")):
        assert r.reconnects >= 1, r
    if name.startswith(("garbage", "corrupt")):
        assert r.corrupt_telegrams >= 1, r
    if name.startswith("stall"):
        assert r.timeouts >= 1 and r.longest_gap_s < 3.0, r  # the watchdog did not wait it out


@pytest.mark.parametrize("name", list(QUICK))
def test_quick_faults(name):
    check(name, QUICK[name])


@pytest.mark.slow
@pytest.mark.parametrize("name", [n for n in FAULTS if n not in QUICK])
def test_every_other_fault(name):
    check(name, 6.0)
