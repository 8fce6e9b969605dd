"""Tiny ray caster for segmenter tests: scans of a few wall segments (m, rad, sensor frame)."""

from __future__ import annotations

import numpy as np


def angles(step_deg: float = 0.5, fov_deg: float = 270.0) -> np.ndarray:
    """``(N,)`` LMS100-like beam angles in rad, centred on the x axis."""
    n = round(fov_deg / step_deg) + 1
    return np.radians(-fov_deg / 2 + step_deg * np.arange(n))


def cast(
    walls: list[tuple[tuple[float, float], tuple[float, float]]],
    ang: np.ndarray,
    sigma: float = 0.0,
    seed: int = 0,
    range_max: float = 20.0,
) -> np.ndarray:
    """``(N,)`` ranges to the nearest wall along each beam (NaN = no hit or beyond range_max)."""
    d = np.stack([np.cos(ang), np.sin(ang)], axis=1)
    best = np.full(ang.shape[0], np.inf)
    for (ax, ay), (bx, by) in walls:
        e = np.array([bx - ax, by - ay])
        a = np.array([ax, ay])
        den = d[:, 0] * e[1] - d[:, 1] * e[0]
        with np.errstate(divide="ignore", invalid="ignore"):
            t = (a[0] * e[1] - a[1] * e[0]) / den
            u = (a[0] * d[:, 1] - a[1] * d[:, 0]) / den
        hit = (np.abs(den) > 1e-12) & (t > 0) & (u >= 0) & (u <= 1)
        best = np.where(hit & (t < best), t, best)
    r = best + sigma * np.random.default_rng(seed).standard_normal(ang.shape[0])
    return np.where(np.isfinite(best) & (r < range_max), r, np.nan)
