"""Segmentation parameters: one frozen set of defaults for every method and every resolution.

Distances are in metres and angles in degrees where named so. Thresholds that must follow the beam
spacing (point counts, gaps) are scaled with the angular step of the scan at run time, so the same
defaults serve 271, 541 and 1081 beams.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, fields, replace

from .errors import SegmenterError

#: The step at which the point-count parameters are given (deg); scaled with the real step.
REFERENCE_STEP_DEG = 0.5


@dataclass(frozen=True)
class Params:
    """Tunable parameters of the segmenters (metres, degrees, counts at 0.5 deg)."""

    range_min: float = 0.05  # m, nearer returns are invalid
    range_max: float = 20.0  # m, returns at or beyond are invalid
    # --- runs (adaptive breakpoints, Borges & Aldon) ---------------------------------------
    gap_lambda_deg: float = 6.0  # deg, smallest incidence to the wall still kept in one run
    gap_sigma: float = 0.03  # m, added to the gap threshold (3 sigma of range noise)
    isolated_max: int = 1  # runs of at most this many points are dropped (spurious, mixed)
    trim_ends: int = 1  # 1: drop a run's end point when it is off the run's line (hybrid) ...
    trim_reach: int = 8  # ... fitted to this many points next to it at 0.5 deg (scaled, >= 4)
    # --- split -------------------------------------------------------------------------------
    d_max: float = 0.05  # m, split threshold at range 0 ...
    d_max_per_m: float = 0.002  # ... growing by this much per metre of range
    # --- RANSAC ------------------------------------------------------------------------------
    eps: float = 0.03  # m, inlier distance at range 0 ...
    eps_per_m: float = 0.001  # ... growing by this much per metre of range
    noise_eps: float = 2.5  # eps is at least this many times the scan's range noise sigma ...
    noise_d_max: float = 3.0  # ... and d_max this many (segmenter.methods.range_noise)
    n_min: int = 8  # inliers for a line at 0.5 deg (scaled with the step) ...
    n_min_floor: int = 6  # ... but never fewer than this
    s: float = 0.99  # probability that one trial draws two inliers
    e: float = 0.3  # outlier fraction assumed inside a split subset
    e_scan: float = 0.8  # outlier fraction assumed by the whole-scan RANSAC baseline
    max_rounds: int = 4  # RANSAC rounds per subset (one line accepted per round)
    corner_reach: float = 0.15  # m, corners: intersection this near both facing line ends
    extend: int = 1  # 1: grow lines over valid points that continue them (grazing walls)
    extend_skip: int = 2  # ... looking past this many consecutive returns in front of the line
    # --- merge -------------------------------------------------------------------------------
    merge_chi2: float = 9.21  # chi-square(2 dof) bound on the (rho, alpha) difference (99 %)
    merge_rms: float = 0.0  # m, ... or when the merged fit's rms stays within this
    merge_gap_beams: int = 2  # beams allowed between merged pieces at 0.5 deg (scaled)
    merge_gap: float = 0.3  # m, endpoint gap allowed between merged pieces (plus beam spacing)
    sigma_min: float = 0.008  # m, floor of the per-point noise used in the covariances
    # --- consolidation (one wall, one line) -------------------------------------------------
    consolidate: int = 1  # 1: merge final lines that are one surface (segmenter.consolidate)
    consolidate_sigma_rho: float = 0.005  # m, model-error floor added to each line's rho sigma
    consolidate_sigma_alpha_deg: float = 0.5  # deg, ... and to its alpha sigma
    consolidate_rms_ratio: float = 1.5  # merged rms within this times the pooled rms
    consolidate_angle_deg: float = 3.0  # deg, directions at most this far apart
    consolidate_gap: float = 2.0  # m, gap along the line at most this (if the scan shows it shut)
    # --- steps (segmenter.steps) -----------------------------------------------------------
    step_alpha: float = 0.001  # a line across a step is split when its chance as one is under
    # --- output ------------------------------------------------------------------------------
    min_length: float = 0.4  # m, shorter lines are dropped (chair legs, bins, corner cuts)
    max_rms: float = 0.0  # m, lines fitting worse than this are dropped (0: keep all)
    min_density: float = 0.5  # inliers / valid beams between a line's first and last inlier
    min_grazing_deg: float = 6.0  # deg, lines that every beam meets at less than this are dropped
    curve_max_length: float = 1.0  # m, lines shorter than this are tested for a bow (pillars)
    curve_t: float = 4.0  # ... and dropped when the bow's t statistic is over this
    explained_share: float = 0.5  # lines whose points other lines explain this much are dropped

    def __post_init__(self) -> None:
        for f in fields(self):
            v = getattr(self, f.name)
            if not isinstance(v, (int, float)) or isinstance(v, bool) or not math.isfinite(v):
                raise SegmenterError(f"parameter {f.name}={v!r} must be a finite number")
        if not 0.0 <= self.range_min < self.range_max:
            raise SegmenterError("need 0 <= range_min < range_max")
        if not 0.0 < self.gap_lambda_deg < 90.0:
            raise SegmenterError("gap_lambda_deg must be in (0, 90)")
        for name in ("d_max", "eps"):
            if getattr(self, name) <= 0:
                raise SegmenterError(f"{name} must be > 0")
        for name in (
            "d_max_per_m",
            "eps_per_m",
            "gap_sigma",
            "merge_gap",
            "merge_rms",
            "min_length",
            "corner_reach",
            "max_rms",
            "consolidate_gap",
            "min_density",
            "curve_max_length",
            "curve_t",
            "consolidate_sigma_rho",
            "consolidate_sigma_alpha_deg",
        ):
            if getattr(self, name) < 0:
                raise SegmenterError(f"{name} must be >= 0")
        if not 0.0 < self.s < 1.0 or not 0.0 <= self.e < 1.0 or not 0.0 <= self.e_scan < 1.0:
            raise SegmenterError("need 0 < s < 1 and 0 <= e, e_scan < 1")
        if self.extend_skip < 0:
            raise SegmenterError("need extend_skip >= 0")
        if not 0.0 <= self.explained_share <= 1.0:
            raise SegmenterError("need 0 <= explained_share <= 1 (0: no such test)")
        if not 0.0 <= self.step_alpha < 1.0:
            raise SegmenterError("need 0 <= step_alpha < 1 (0: no step test)")
        if self.trim_reach < 2:
            raise SegmenterError("need trim_reach >= 2")
        if self.n_min < 2 or self.n_min_floor < 2 or self.max_rounds < 1 or self.isolated_max < 0:
            raise SegmenterError("need n_min, n_min_floor >= 2, max_rounds >= 1, isolated_max >= 0")
        if self.merge_chi2 <= 0 or self.sigma_min <= 0 or self.merge_gap_beams < 0:
            raise SegmenterError("need merge_chi2 > 0, sigma_min > 0, merge_gap_beams >= 0")
        if self.consolidate_rms_ratio < 1.0 or not 0.0 < self.consolidate_angle_deg < 90.0:
            raise SegmenterError(
                "need consolidate_rms_ratio >= 1 and consolidate_angle_deg in (0, 90)"
            )

    @classmethod
    def from_kwargs(cls, **kwargs: object) -> Params:
        """Build from keyword arguments, with a clear error for an unknown name."""
        known = {f.name for f in fields(cls)}
        unknown = sorted(set(kwargs) - known)
        if unknown:
            raise SegmenterError(
                f"unknown segmenter parameter(s) {', '.join(unknown)}; "
                f"known: {', '.join(sorted(known))}"
            )
        return replace(cls(), **kwargs)  # type: ignore[arg-type]


def ransac_trials(s: float, e: float) -> int:
    """Trials ``m = log(1 - s) / log(1 - (1 - e)^2)`` so that one draws two inliers with prob. s."""
    w = (1.0 - e) ** 2
    if w >= 1.0:
        return 1
    return max(1, math.ceil(math.log(1.0 - s) / math.log(1.0 - w)))


def scaled_count(count_at_ref: int, step_rad: float, floor: int) -> int:
    """A point count given at 0.5 deg, scaled to the scan's step (never under ``floor``)."""
    step_deg = math.degrees(abs(step_rad)) if step_rad else REFERENCE_STEP_DEG
    return max(floor, round(count_at_ref * REFERENCE_STEP_DEG / step_deg))
