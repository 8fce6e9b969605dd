"""CARMEN logs: FLASER at 180 and 361 beams, ROBOTLASER1, gzip, damaged lines, --topic."""

from __future__ import annotations

import math

import numpy as np
import pytest

from driver.captures import ScanReadStats, detect_scan_format, read_laser_scans
from driver.errors import CaptureError
from tests.driver.captures.scenes import (
    carmen_geometry,
    flaser_line,
    robotlaser_line,
    room_ranges,
    write_carmen,
)


@pytest.mark.parametrize(("beams", "step_deg"), [(180, 1.0), (361, 0.5)])
@pytest.mark.parametrize("name", ["log.txt", "log.gz"])
def test_flaser_geometry_ranges_and_stamps(tmp_path, beams, step_deg, name):
    path = write_carmen(tmp_path / name, 5, beams)
    assert detect_scan_format(path) == "carmen"
    stats = ScanReadStats()
    scans = list(read_laser_scans(path, stats=stats))
    assert len(scans) == 5 and stats.scans == 5 and stats.skipped == 0
    assert stats.format == "CARMEN log (FLASER)"
    s = scans[0]
    assert s.n_beams == beams and s.source == "FLASER"
    assert s.step == pytest.approx(math.radians(step_deg))
    assert s.angles[0] == pytest.approx(-s.angles[-1])  # centred on the forward axis
    if beams == 361:
        assert s.angles[0] == pytest.approx(-math.pi / 2)
    np.testing.assert_allclose(s.ranges, room_ranges(carmen_geometry(beams)), atol=6e-4)
    assert [x.stamp for x in scans] == pytest.approx([1000.0 + 0.04 * k for k in range(5)])
    assert s.pose == (1.0, 2.0, 0.1)  # the laser pose of the line


def test_damaged_lines_are_skipped_and_counted(tmp_path):
    ranges = room_ranges(carmen_geometry(180))
    good = flaser_line("FLASER", ranges, 2000.0)
    extra = [
        good.rsplit(" ", 20)[0],  # cut short: fewer values than the count says
        good.replace(" 1.0 2.0 0.1", " x y z", 1),  # a pose that is not a number (ignored)
        "FLASER 180 1.0 2.0 oops",
        good,
    ]
    path = write_carmen(tmp_path / "damaged.log", 3, 180, extra=extra)
    stats = ScanReadStats()
    scans = list(read_laser_scans(path, stats=stats))
    assert stats.skipped == 2 and len(scans) == 5
    assert "line 9 " in stats.reasons[0] and "180 beams announced" in stats.reasons[0]
    assert scans[-1].stamp == pytest.approx(2000.0)
    assert scans[3].pose is None and scans[-1].pose == (1.0, 2.0, 0.1)  # "x y z": no pose


def test_the_logs_laser_max_params_make_no_return_readings_nan(tmp_path):
    # a SICK LMS2xx in a Radish log writes 81.83 m for no return; PARAM lines give the maximum
    ranges = room_ranges(carmen_geometry(180))
    ranges[[3, 50]] = 81.83
    ranges[7] = 49.0
    lines = [
        "PARAM robot_front_laser_max 50.0 pc 0.0",
        "PARAM robot_rear_laser_max oops pc 0.0",  # not a number: ignored
        flaser_line("FLASER", ranges, 1000.0),
        flaser_line("RLASER", ranges, 1000.0),
    ]
    path = tmp_path / "max.log"
    path.write_text("\n".join(lines) + "\n")
    (front,) = read_laser_scans(path)
    assert np.isnan(front.ranges[[3, 50]]).all() and front.ranges[7] == pytest.approx(49.0)
    assert np.isfinite(np.delete(front.ranges, [3, 50])).all()
    (rear,) = read_laser_scans(path, topic="RLASER")  # no maximum given for it: kept
    assert rear.ranges[3] == pytest.approx(81.83)


def test_robotlaser_with_its_own_geometry_max_range_and_remissions(tmp_path):
    inc = math.radians(0.25)
    angles = -math.radians(135) + inc * np.arange(1081)
    ranges = room_ranges(angles)
    ranges[100] = 30.0  # = maximum_range: no echo
    path = tmp_path / "robot.log"
    path.write_text(robotlaser_line(ranges, -math.radians(135), inc, 5.5, 30.0) + "\n")
    (s,) = read_laser_scans(path)
    assert s.n_beams == 1081 and s.source == "ROBOTLASER1" and s.stamp == pytest.approx(5.5)
    np.testing.assert_allclose(s.angles, angles, atol=1e-5)  # 6 decimals in the log
    assert np.isnan(s.ranges[100]) and np.isfinite(s.ranges[:100]).all()
    assert s.intensities is not None and s.intensities[7] == 7.0
    assert s.pose == (1.5, -0.5, 0.25)  # the laser pose, not the robot's


def test_one_laser_kind_is_read_and_topic_picks_another(tmp_path):
    ranges = room_ranges(carmen_geometry(181))
    extra = [flaser_line("RLASER", ranges[::-1], 3000.0 + k) for k in range(2)]
    path = write_carmen(tmp_path / "two.log", 3, 181, extra=extra)
    stats = ScanReadStats()
    assert len(list(read_laser_scans(path, stats=stats))) == 3
    assert "RLASER" in stats.notes[0] and "--topic" in stats.notes[0]
    rear = list(read_laser_scans(path, topic="RLASER"))
    assert len(rear) == 2 and rear[0].source == "RLASER" and rear[0].n_beams == 181
    with pytest.raises(CaptureError, match="no laser lines \\(ROBOTLASER1\\); it has FLASER"):
        list(read_laser_scans(path, topic="ROBOTLASER1"))
    with pytest.raises(CaptureError, match="laser messages are"):
        list(read_laser_scans(path, topic="/scan"))


def test_angle_range_replaces_the_guessed_geometry(tmp_path):
    path = write_carmen(tmp_path / "fov.log", 1, 180)
    (s,) = read_laser_scans(path, angles=(math.radians(-45), math.radians(45)))
    assert s.angles[0] == pytest.approx(math.radians(-45))
    assert s.angles[-1] == pytest.approx(math.radians(45))


def test_a_log_without_laser_lines_is_an_error(tmp_path):
    path = tmp_path / "odom.log"
    path.write_text("# CARMEN Logfile\nODOM 1 2 3 0 0 0 1.0 pc 1.0\n")
    with pytest.raises(CaptureError, match=r"odom\.log: read as a CARMEN log: no laser lines"):
        list(read_laser_scans(path))
