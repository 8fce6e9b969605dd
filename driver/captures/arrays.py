"""Plain arrays of ranges: JSON, JSON lines (plain or gzip) and numpy ``.npy`` / ``.npz``.

JSON: an object per scan (the whole document, each item of a list, or each line of a JSON lines
file) with ``ranges`` (m; a list, or a list of lists for several scans of one geometry) and the
beam angles as one of (rad):

* ``bearings`` or ``angles``: one angle per beam (kam3k/laser_line_extraction's sample scans are
  ``{"ranges": [...], "bearings": [...]}``);
* the LaserScan fields ``angle_min`` and ``angle_increment`` (or ``angle_max``: beams spread
  from ``angle_min`` to ``angle_max`` inclusive).

Optional: ``intensities``, ``range_min`` / ``range_max`` (m), and a time: ``stamp`` (s) or a
ROS ``header.stamp`` (``sec``/``secs`` and ``nanosec``/``nsecs``). ``angles=(min, max)`` given
by the caller (``--angle-min`` / ``--angle-max``) fills in for files without angles. A line or
item that is not such an object is skipped and counted.

numpy: a ``.npy`` array of ranges, ``(N,)`` (one scan) or ``(S, N)`` (S scans), needs the angle
range from the caller. A ``.npz`` holds ``ranges`` (or a single array) and optionally
``angles`` / ``bearings`` ``(N,)``, ``angle_min`` with ``angle_max`` or ``angle_increment``,
``stamps`` ``(S,)`` s and ``intensities`` of the shape of ``ranges``.
"""

from __future__ import annotations

import itertools
import json
import math
import zipfile
from collections.abc import Iterator, Mapping
from pathlib import Path
from typing import Any

import numpy as np

from driver.captures.base import LaserScan, ScanReadStats, clean_ranges, spanned_angles
from driver.captures.carmen import open_text
from driver.errors import CaptureError
from driver.scan import beam_angles

NO_ANGLES = (
    "no beam angles: give bearings or angles, angle_min with angle_increment or angle_max, "
    "or the angle range (--angle-min DEG --angle-max DEG)"
)


def _stamp_of(doc: Mapping[str, Any]) -> float | None:
    if isinstance(doc.get("stamp"), int | float):
        return float(doc["stamp"])
    header = doc.get("header")
    st = header.get("stamp") if isinstance(header, Mapping) else None
    if isinstance(st, Mapping):
        sec = st.get("sec", st.get("secs", 0))
        nsec = st.get("nanosec", st.get("nsecs", 0))
        return float(sec) + float(nsec) * 1e-9
    return float(st) if isinstance(st, int | float) else None


def _angles_of(doc: Mapping[str, Any], n: int, default: tuple[float, float] | None) -> np.ndarray:
    for key in ("bearings", "angles"):
        if key in doc:
            a = np.asarray(doc[key], dtype=np.float64)
            if a.shape != (n,):
                raise ValueError(f"{a.shape[0] if a.ndim == 1 else a.shape} {key} for {n} ranges")
            return a
    if "angle_min" in doc and "angle_increment" in doc:
        return beam_angles(float(doc["angle_min"]), float(doc["angle_increment"]), n)
    if "angle_min" in doc and "angle_max" in doc:
        return spanned_angles(float(doc["angle_min"]), float(doc["angle_max"]), n)
    if default is not None:
        return spanned_angles(default[0], default[1], n)
    raise ValueError(NO_ANGLES)


def scans_of_object(doc: Any, default: tuple[float, float] | None, source: str) -> list[LaserScan]:
    """The scans of one JSON object (``ValueError`` when it is not a scan object)."""
    if not isinstance(doc, Mapping) or "ranges" not in doc:
        raise ValueError("not an object with ranges")
    values = np.asarray(doc["ranges"], dtype=np.float64)
    rows = values if values.ndim == 2 else values.reshape(1, -1)
    if values.ndim not in (1, 2) or rows.shape[1] == 0:
        raise ValueError(f"ranges of shape {values.shape}")
    angles = _angles_of(doc, rows.shape[1], default)
    rmin = float(doc.get("range_min", 0.0) or 0.0)
    rmax = float(doc.get("range_max", 0.0) or 0.0)
    inten = np.asarray(doc.get("intensities") or [], dtype=np.float32)
    inten_rows = inten if inten.shape == rows.shape else inten.reshape(1, -1)
    i_rows = inten_rows if inten_rows.shape == rows.shape else [None] * len(rows)
    top = rmax if rmax > 0 else math.inf
    stamp = _stamp_of(doc)
    return [
        LaserScan(clean_ranges(row, rmin, top), angles, stamp, i_row, source)
        for row, i_row in zip(rows, i_rows, strict=True)
    ]


def _is_one_object(line: str) -> bool:
    """True when ``line`` is a complete JSON object on its own (a JSON lines file's first line)."""
    try:
        return isinstance(json.loads(line), dict)
    except ValueError:
        return False


def read_json_scans(
    path: Path, stats: ScanReadStats, angles: tuple[float, float] | None = None
) -> Iterator[LaserScan]:
    """The scans of a JSON document or a JSON lines file (see the module docstring).

    JSON lines (a first line that is a whole object, and more lines after it) are read line by
    line; anything else is parsed as one document."""
    with open_text(path) as f:
        head: list[tuple[int, str]] = []  # the first two lines that are not blank
        lineno = 0
        for lineno, line in enumerate(f, 1):  # lineno is used after the loop too
            if line.strip():
                head.append((lineno, line))
                if len(head) == 2:
                    break
        if len(head) == 2 and _is_one_object(head[0][1]):
            stats.format = "JSON lines"
            lines = itertools.chain(head, enumerate(f, lineno + 1))
            for k, line in lines:
                if not line.strip():
                    continue
                try:
                    yield from scans_of_object(json.loads(line), angles, "jsonl")
                except (ValueError, TypeError) as exc:
                    stats.skip(f"line {k}: {exc}")
            return
        text = "".join(line for _k, line in head) + f.read()
    stats.format = "JSON"
    try:
        doc = json.loads(text)
    except ValueError as exc:
        raise CaptureError(f"{path}: read as JSON: not valid JSON ({exc})") from exc
    items = doc if isinstance(doc, list) else [doc]
    for k, item in enumerate(items):
        try:
            yield from scans_of_object(item, angles, "json")
        except (ValueError, TypeError) as exc:
            stats.skip(f"item {k}: {exc}")


def read_array_scans(
    path: Path, stats: ScanReadStats, angles: tuple[float, float] | None = None
) -> Iterator[LaserScan]:
    """The scans of a ``.npy`` or ``.npz`` file (see the module docstring)."""
    with path.open("rb") as f:
        npz = f.read(4) == b"PK\x03\x04"
    if npz:
        stats.format = ".npz arrays"
        try:
            with np.load(path, allow_pickle=False) as z:
                arrays = {k: z[k] for k in z.files}
        except (ValueError, OSError, zipfile.BadZipFile, EOFError) as exc:
            raise CaptureError(f"{path}: not a readable .npz archive: {exc}") from exc
        if "ranges" in arrays:
            ranges = arrays["ranges"]
        elif len(arrays) == 1:
            ranges = next(iter(arrays.values()))
        else:
            raise CaptureError(
                f"{path}: read as .npz: no 'ranges' array (it has {', '.join(sorted(arrays))})"
            )
    else:
        stats.format = ".npy array"
        try:
            ranges = np.load(path, allow_pickle=False)
        except (ValueError, OSError, EOFError) as exc:
            raise CaptureError(f"{path}: not a readable .npy array: {exc}") from exc
        arrays = {}
    if ranges.dtype.kind not in "fiu" or ranges.ndim not in (1, 2) or ranges.shape[-1] == 0:
        raise CaptureError(
            f"{path}: read as {stats.format}: ranges must be a numeric (N,) or (S, N) array, "
            f"got {ranges.dtype} {ranges.shape}"
        )
    rows = ranges.reshape(1, -1) if ranges.ndim == 1 else ranges
    doc: dict[str, Any] = {
        k: (v if v.ndim else v.item())
        for k, v in arrays.items()
        if k in ("bearings", "angles", "angle_min", "angle_max", "angle_increment")
    }
    try:
        scan_angles = _angles_of(doc, rows.shape[1], angles)
    except ValueError as exc:
        raise CaptureError(f"{path}: read as {stats.format}: {exc}") from exc
    stamps = arrays.get("stamps", arrays.get("stamp"))
    if stamps is not None and np.shape(stamps) != (rows.shape[0],):
        raise CaptureError(f"{path}: {np.shape(stamps)} stamps for {rows.shape[0]} scans")
    inten = arrays.get("intensities")
    if inten is not None:
        inten = inten.reshape(rows.shape) if inten.size == rows.size else None
    for k, row in enumerate(rows):
        yield LaserScan(
            clean_ranges(row),
            scan_angles,
            None if stamps is None else float(stamps[k]),
            None if inten is None else inten[k].astype(np.float32),
            "ranges",
        )
