"""``scanseg plot``: a PNG of a real capture's scan, a synthetic scan drawn directly, and clear
errors (a missing [plot] extra, a scan index beyond the capture)."""

from __future__ import annotations

import struct
import subprocess
import sys
from pathlib import Path

import pytest

DATA = Path(__file__).resolve().parents[1] / "data"
CAPTURE = DATA / "sick_scan_xd__20210302_lms511.pcapng.json"
PNG_SIGNATURE = b"\x89PNG\r\n\x1a\n"

pytest.importorskip("matplotlib")  # the [plot] extra; the test extra installs it


def png_size(path: Path) -> tuple[int, int]:
    data = path.read_bytes()
    assert data[:8] == PNG_SIGNATURE
    assert data[12:16] == b"IHDR"
    return struct.unpack(">II", data[16:24])


def scanseg(*argv: str) -> subprocess.CompletedProcess[str]:
    return subprocess.run(
        [sys.executable, "-m", "service.cli.main", *argv],
        stdin=subprocess.DEVNULL,
        capture_output=True,
        text=True,
        timeout=60,
    )


def test_draw_a_synthetic_scan(tmp_path: Path):
    from segmenter import make_segmenter
    from service.cli import plot
    from service.sources import SyntheticSource

    scan = SyntheticSource("office", step_deg=0.5).make_scan(0)
    lines = make_segmenter("hybrid")(scan.ranges, scan.angles)
    assert lines
    out = tmp_path / "synthetic.png"
    plot.draw(scan.ranges, scan.angles, lines, str(out), title="office", dpi=100)
    assert png_size(out) == (800, 800)
    assert out.stat().st_size > 20_000


def test_plot_writes_a_png_of_a_real_capture(tmp_path: Path):
    out = tmp_path / "scan.png"
    proc = scanseg("plot", str(CAPTURE), "--scan", "1", "--out", str(out))
    assert proc.returncode == 0, proc.stderr
    assert proc.stdout.startswith(f"wrote {out}: scan 1, 1141 beams, ")
    assert out.stat().st_size > 20_000
    assert png_size(out) == (1200, 1200)  # 8 x 8 in at 150 dpi


def test_plot_reads_pcapng_and_takes_the_last_scan(tmp_path: Path):
    out = tmp_path / "last.png"
    pcap = DATA / "sick_scan_xd__example.pcapng"
    proc = scanseg("plot", str(pcap), "--scan", "-1", "--method", "split", "--out", str(out))
    assert proc.returncode == 0, proc.stderr
    assert png_size(out) == (1200, 1200) and out.stat().st_size > 20_000


def test_scan_beyond_the_capture_is_a_usage_error(tmp_path: Path):
    proc = scanseg("plot", str(CAPTURE), "--scan", "100000", "--out", str(tmp_path / "x.png"))
    assert proc.returncode == 2
    assert "--scan 100000" in proc.stderr and "scans" in proc.stderr
    assert not (tmp_path / "x.png").exists()


def test_capture_without_scans_is_an_error(tmp_path: Path):
    objects = DATA / "sick_scan_xd__20221018_rms_1xxx_ascii_rms2_objects.pcapng.json"
    proc = scanseg("plot", str(objects), "--out", str(tmp_path / "x.png"))
    assert proc.returncode == 1
    assert "no LMDscandata scans" in proc.stderr and "Traceback" not in proc.stderr


BLOCK_MATPLOTLIB = """
import sys
class Block:
    def find_spec(self, name, path=None, target=None):
        if name == "matplotlib" or name.startswith("matplotlib."):
            raise ImportError("No module named 'matplotlib'")
sys.meta_path.insert(0, Block())
from service.cli.main import main
sys.exit(main(sys.argv[1:]))
"""


def test_without_matplotlib_the_error_names_the_extra(tmp_path: Path):
    proc = subprocess.run(
        [
            sys.executable,
            "-c",
            BLOCK_MATPLOTLIB,
            "plot",
            str(CAPTURE),
            "--out",
            str(tmp_path / "x.png"),
        ],
        capture_output=True,
        text=True,
        timeout=60,
    )
    assert proc.returncode == 2, proc.stderr
    assert "scanseg[plot]" in proc.stderr and "Traceback" not in proc.stderr
