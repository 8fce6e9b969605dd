"""Scan sources of the fake sensor: synthetic scenes and replays of recordings.

A source hands the device one :class:`SourceFrame` per scan. Synthetic frames cover the whole
270 deg field on the device's angular grid (541 beams at 0.5 deg, 1081 at 0.25 deg; device angle =
sensor angle + 90 deg, so beam 0 is at device -45 deg); the device crops them to the output range.
Replayed frames carry the recorded scan, which the device re-emits with fresh counters, time
stamps and checksum.
"""

from __future__ import annotations

import math
import os
from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any, Protocol

import numpy as np

from driver.errors import CaptureError, ConfigError

#: Device angle of beam 0 (1/10000 deg) and the field of view of the LMS100.
DEVICE_START_ANGLE = -450000
DEVICE_STOP_ANGLE = 2250000


def n_beams_for(resolution: int) -> int:
    """Beams over the 270 deg field at ``resolution`` (1/10000 deg): 5000 -> 541, 2500 -> 1081."""
    return (DEVICE_STOP_ANGLE - DEVICE_START_ANGLE) // resolution + 1


@dataclass(frozen=True, eq=False)
class SourceFrame:
    """One scan from a source.

    ``dist_mm``: ``(N,)`` uint16 DIST1 raw values in mm over the full field (0 = no echo).
    ``rssi``: ``(N,)`` uint16 remission (0..65535; the device shifts it to 8 bits when the scan
    carries 8-bit RSSI), or ``None``. ``truth``: the ground truth (a
    :class:`fakesensor.scene.SyntheticScan`) for synthetic frames. ``recorded``: a recorded
    :class:`driver.cola.ScanData` to re-emit (replay), in which case ``dist_mm`` is unused.
    """

    dist_mm: np.ndarray | None
    rssi: np.ndarray | None = None
    truth: Any = None
    recorded: Any = None


class ScanSource(Protocol):
    """What the device asks a source for."""

    def frame(self, index: int, resolution: int) -> SourceFrame:
        """Frame ``index`` (0, 1, 2, ... since power-up) at ``resolution`` (1/10000 deg)."""
        ...

    def interval(self, index: int) -> float | None:
        """Seconds from frame ``index`` to frame ``index + 1`` as recorded, or ``None`` to pace
        by the configured scan frequency."""
        ...


def ranges_to_mm(ranges: np.ndarray) -> np.ndarray:
    """``(N,)`` float metres (NaN = no echo) -> ``(N,)`` uint16 mm, 0 = no echo, 1..65535."""
    r = np.asarray(ranges, dtype=np.float64)
    mm = np.zeros(r.shape, dtype=np.uint16)
    ok = np.isfinite(r) & (r > 0)
    mm[ok] = np.clip(np.rint(r[ok] * 1000.0), 1, 65535).astype(np.uint16)
    return mm


def remission_for(ranges: np.ndarray) -> np.ndarray:
    """A plausible ``(N,)`` uint16 remission for ranges in m: strong near, weaker far, 0 for no
    echo (a synthetic stand-in; real remission depends on the surface)."""
    r = np.asarray(ranges, dtype=np.float64)
    out = np.zeros(r.shape, dtype=np.uint16)
    ok = np.isfinite(r) & (r > 0)
    out[ok] = np.clip(60000.0 * np.exp(-r[ok] / 12.0), 256, 65535).astype(np.uint16)
    return out


class SceneSource:
    """Synthetic scans of a scene (:mod:`fakesensor.scene`), deterministic for ``seed``.

    ``scene``: a built-in name, a map file path or a ``SceneMap``. ``pose``: a fixed sensor pose
    (default: the scene's first pose); ``path``: poses to walk, one per scan (loops); ``walk``:
    walk the scene's own path. ``model``: a ``MeasurementModel`` (default: the LMS100 one).
    """

    def __init__(
        self,
        scene: Any = "office",
        *,
        pose: Any = None,
        path: Sequence[Any] | None = None,
        walk: bool = False,
        seed: int = 0,
        model: Any = None,
    ) -> None:
        from fakesensor import scene as sc

        self._sc = sc
        self.scene = sc.resolve_scene(scene) if isinstance(scene, str | os.PathLike) else scene
        if path is None and walk:
            path = self.scene.path()
        if path is None:
            if pose is None and self.scene.poses:
                pose = self.scene.poses[0]
            elif pose is None:  # the centre of the scene
                x0, y0, x1, y1 = self.scene.bounds()
                pose = sc.Pose((x0 + x1) / 2.0, (y0 + y1) / 2.0, 0.0)
            path = (pose,)
        self.path = tuple(path)
        self.seed = seed
        self.model = model if model is not None else sc.MeasurementModel()
        self._sims: dict[int, Any] = {}

    def _simulator(self, resolution: int) -> Any:
        sim = self._sims.get(resolution)
        if sim is None:
            geometry = self._sc.BeamGeometry.lms100(resolution / 10000.0)
            if geometry.n_beams != n_beams_for(resolution):
                raise ConfigError(f"beam geometry {geometry.n_beams} != {n_beams_for(resolution)}")
            sim = self._sc.SceneSimulator(
                self.scene, geometry, self.model, path=self.path, seed=self.seed
            )
            self._sims[resolution] = sim
        return sim

    def frame(self, index: int, resolution: int) -> SourceFrame:
        scan = self._simulator(resolution).scan(index)
        return SourceFrame(ranges_to_mm(scan.ranges), remission_for(scan.ranges), truth=scan)

    def interval(self, index: int) -> float | None:
        return None


class ReplaySource:
    """Re-emits the scans of a recording, forward, looping.

    ``path``: anything :func:`driver.captures.read_capture` reads (raw CoLa streams, pcap/pcapng,
    sick_scan_xd pcapng.json, our recordings). Retransmitted duplicates are dropped (a scan whose
    telegram bytes equal one of the previous 8). ``pace``: ``"recorded"`` reproduces the recorded
    gaps (the loop closes with the median gap), ``"frequency"`` uses the device's frequency.
    """

    def __init__(self, path: str | os.PathLike[str], *, pace: str = "recorded") -> None:
        if pace not in ("recorded", "frequency"):
            raise ConfigError(f"replay pace must be 'recorded' or 'frequency', not {pace!r}")
        self.path = os.fspath(path)
        self.pace = pace
        scans, times = load_recorded_scans(self.path)
        if not scans:
            raise CaptureError(f"{self.path}: no LMDscandata scans in this capture")
        self.scans: tuple[Any, ...] = tuple(scans)
        gaps = np.diff(np.asarray(times, dtype=np.float64)) if len(times) > 1 else np.array([])
        good = gaps[np.isfinite(gaps) & (gaps > 0)]
        loop_gap = float(np.median(good)) if good.size else 0.02
        gaps = np.where(np.isfinite(gaps) & (gaps > 0), gaps, loop_gap)
        self._gaps = (*tuple(float(g) for g in gaps), loop_gap)

    def __len__(self) -> int:
        return len(self.scans)

    def frame(self, index: int, resolution: int) -> SourceFrame:
        return SourceFrame(None, recorded=self.scans[index % len(self.scans)])

    def interval(self, index: int) -> float | None:
        return None if self.pace == "frequency" else self._gaps[index % len(self._gaps)]


def load_recorded_scans(path: str) -> tuple[list[Any], list[float]]:
    """The distinct recorded scans (``ScanData``) of a capture (:func:`driver.captures.read_scans`)
    and their times (s; NaN when the format has none). A scan whose telegram repeats one of the
    previous 8 (a TCP retransmission the capture saw) is dropped."""
    from driver.captures import read_scans

    scans: list[Any] = []
    times: list[float] = []
    recent: list[bytes] = []
    for item, scan in read_scans(path):
        key = repr(_scan_key(scan)).encode()
        if key in recent:
            continue
        recent.append(key)
        del recent[:-8]
        scans.append(scan)
        times.append(math.nan if item.time is None else float(item.time))
    return scans, times


def _scan_key(scan: Any) -> tuple:
    chans = tuple((c.name, c.values.tobytes()) for c in (*scan.channels16, *scan.channels8))
    return (scan.telegram_counter, scan.scan_counter, scan.time_since_startup_us, chans)
