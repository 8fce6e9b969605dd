"""The evaluation suite of ``scanseg eval``: every segmentation method against ground truth.

A suite is made with the fake sensor's scene generator (:mod:`fakesensor.scene`): every scene kind
(with random clutter added), at 271, 541 and 1081 beams, with 0, 2, 5 and 10 % spurious returns,
mixed pixels on, from ``poses`` poses per scene picked along the scene's walk (the same poses and
clutter for every configuration, so configurations compare). Every method of
:data:`segmenter.METHODS` (or the ``--method`` ones) segments every scan; the matching rule and
metrics are those of :mod:`segmenter.evaluation`. Deterministic for ``--seed``.

Output: a table method x beams x spurious -> TruePos, FalsePos, angle and offset errors of the
matches, the paper metric, ms per scan (the segmenter only, mean, one thread); then totals per
method and per method x scene kind. ``--json`` prints one JSON object instead. A progress bar
goes to stderr.
"""

from __future__ import annotations

import argparse
import json
import math
import sys
import time
import zlib
from collections.abc import Callable, Iterator, Sequence
from dataclasses import dataclass, field, replace
from typing import Any, TextIO

import numpy as np

from scanseg.errors import ConfigError


@dataclass(frozen=True)
class Suite:
    """What to evaluate: scene kinds x beam counts x spurious ratios, ``poses`` per scene."""

    name: str
    scenes: tuple[str, ...] = ("office", "corridor", "hall", "lab")
    beams: tuple[int, ...] = (271, 541, 1081)
    spurious: tuple[float, ...] = (0.0, 0.02, 0.05, 0.10)
    poses: int = 10
    clutter: int = 8  # random objects added to each scene
    mixed_pixels: bool = True
    dropout: float = 0.0
    yaw_jitter_deg: float = 30.0  # headings vary around the walk's direction
    description: str = ""

    @property
    def n_scans(self) -> int:
        return len(self.scenes) * len(self.beams) * len(self.spurious) * self.poses


SUITES: dict[str, Suite] = {
    "default": Suite("default", description="4 scenes x 3 beam counts x 4 spurious ratios x 10"),
    "full": Suite("full", poses=40, description="as default, 40 poses per scene"),
    "quick": Suite(
        "quick",
        beams=(271, 541),
        spurious=(0.0, 0.05),
        poses=2,
        description="a smoke test: 2 beam counts x 2 spurious ratios x 2 poses",
    ),
}

_BEAMS_TO_STEP = {271: 1.0, 541: 0.5, 1081: 0.25}


@dataclass(frozen=True, eq=False)
class Case:
    """One synthetic scan of the suite, with its configuration."""

    scene: str
    beams: int
    spurious: float
    pose_index: int
    scan: Any  # fakesensor.scene.SyntheticScan


@dataclass
class Results:
    """Tallies by (method, beams, spurious) and by (method, scene)."""

    suite: Suite
    seed: int
    methods: tuple[str, ...]
    by_config: dict[tuple[str, int, float], Any] = field(default_factory=dict)
    by_scene: dict[tuple[str, str], Any] = field(default_factory=dict)
    by_method: dict[str, Any] = field(default_factory=dict)
    #: per scan: (method, scene, beams, spurious, pose index on the walk, missed, false pos.)
    scans: list[tuple[str, str, int, float, int, int, int]] = field(default_factory=list)


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument(
        "--suite",
        default="default",
        choices=sorted(SUITES),
        help="which suite (default: default = 4 scenes x 271/541/1081 beams x 0/2/5/10 %% "
        "spurious x 10 poses; quick; full = 40 poses)",
    )
    parser.add_argument("--json", action="store_true", help="print one JSON object")
    parser.add_argument(
        "--method",
        action="append",
        default=None,
        metavar="NAME",
        help="evaluate only this method (repeatable; default: every method)",
    )
    parser.add_argument("--seed", type=int, default=0, help="seed of scenes, noise and RANSAC")
    parser.add_argument(
        "--poses", type=int, default=None, help="poses per scene (default: the suite's)"
    )
    parser.add_argument(
        "--scene",
        action="append",
        default=None,
        metavar="NAME",
        help="only this scene kind (repeatable: office, corridor, hall, lab)",
    )
    parser.add_argument(
        "--step",
        action="append",
        type=float,
        default=None,
        metavar="DEG",
        help="only scans at this angular step (repeatable: 1 = 271, 0.5 = 541, 0.25 = 1081 beams)",
    )
    parser.add_argument(
        "--spurious",
        action="append",
        type=float,
        default=None,
        metavar="RATIO",
        help="spurious-return ratios to use instead of the suite's (repeatable, 0..1)",
    )
    parser.add_argument(
        "--worst",
        type=int,
        default=0,
        metavar="N",
        help="also list the N scans per method with the most misses + false positives",
    )


def run(args: argparse.Namespace) -> int:
    import segmenter  # lazy: only this command needs the segmenters

    methods = tuple(dict.fromkeys(args.method)) if args.method else tuple(segmenter.METHODS)
    unknown = [m for m in methods if m not in segmenter.METHODS]
    if unknown:
        raise ConfigError(f"unknown method {unknown[0]!r}; methods: {', '.join(segmenter.METHODS)}")
    if args.seed < 0:
        raise ConfigError(f"--seed must be >= 0, got {args.seed}")
    suite = _configure(SUITES[args.suite], args)

    def factory(method: str, rng: np.random.Generator) -> Callable:
        return segmenter.make_segmenter(method, rng=rng)

    progress = Progress(len(methods) * suite.n_scans, sys.stderr)
    results = run_suite(suite, methods, factory, seed=args.seed, progress=progress)
    progress.done()
    if args.json:
        doc = results_to_dict(results)
        if args.worst:
            doc["worst"] = worst_scans(results, args.worst)
        print(json.dumps(doc, indent=1))
    else:
        print(format_results(results))
        if args.worst:
            print()
            print(format_worst(worst_scans(results, args.worst)))
    return 0


def _configure(suite: Suite, args: argparse.Namespace) -> Suite:
    """The suite narrowed or changed by --poses, --scene, --step, --spurious."""
    if args.poses is not None:
        if args.poses < 1:
            raise ConfigError(f"--poses must be >= 1, got {args.poses}")
        suite = replace(suite, poses=args.poses)
    if args.scene:
        bad = [n for n in args.scene if n not in suite.scenes]
        if bad:
            raise ConfigError(f"unknown scene {bad[0]!r}; scenes: {', '.join(suite.scenes)}")
        suite = replace(suite, scenes=tuple(dict.fromkeys(args.scene)))
    if args.step:
        steps = {v: k for k, v in _BEAMS_TO_STEP.items()}
        bad = [x for x in args.step if x not in steps]
        if bad:
            raise ConfigError(f"--step must be 1, 0.5 or 0.25 deg, got {bad[0]}")
        suite = replace(suite, beams=tuple(sorted({steps[x] for x in args.step})))
    if args.spurious:
        bad = [x for x in args.spurious if not 0.0 <= x <= 1.0]
        if bad:
            raise ConfigError(f"--spurious must be a ratio in [0, 1], got {bad[0]}")
        suite = replace(suite, spurious=tuple(dict.fromkeys(args.spurious)))
    if args.worst < 0:
        raise ConfigError(f"--worst must be >= 0, got {args.worst}")
    return suite


# --- the suite ------------------------------------------------------------------------------


def make_cases(suite: Suite, seed: int = 0) -> Iterator[Case]:
    """The suite's scans, scene by scene, then beams, then spurious ratio, then pose."""
    from fakesensor.scene import (
        SCENES,
        BeamGeometry,
        MeasurementModel,
        Pose,
        SceneSimulator,
        add_clutter,
        builtin_scene,
    )

    for name in suite.scenes:
        base = builtin_scene(name)
        # seeded by the scene's own index: the same poses and clutter whatever else is chosen
        rng = np.random.default_rng([seed, SCENES.index(name)])
        walk = base.path()
        picks = np.sort(rng.choice(len(walk), size=min(suite.poses, len(walk)), replace=False))
        jitter = np.radians(rng.uniform(-suite.yaw_jitter_deg, suite.yaw_jitter_deg, picks.size))
        poses = [
            Pose(walk[i].x, walk[i].y, walk[i].theta + float(d))
            for i, d in zip(picks.tolist(), jitter, strict=True)
        ]
        scene = add_clutter(base, rng, suite.clutter, keep_clear=poses)
        for beams in suite.beams:
            geometry = BeamGeometry.lms100(_BEAMS_TO_STEP[beams])
            for spurious in suite.spurious:
                model = MeasurementModel(
                    spurious_ratio=spurious,
                    mixed_pixels=suite.mixed_pixels,
                    dropout_ratio=suite.dropout,
                )
                sim = SceneSimulator(scene, geometry, model, path=poses, seed=seed)
                for i in range(len(poses)):
                    yield Case(name, beams, spurious, int(picks[i]), sim.scan(i))


def run_suite(
    suite: Suite,
    methods: Sequence[str],
    factory: Callable[[str, np.random.Generator], Callable],
    *,
    seed: int = 0,
    progress: Progress | None = None,
) -> Results:
    """Segment every scan of ``suite`` with every method (``factory(method, rng)`` makes the
    segmenter) and score it. One segmenter per (method, scene, beams, spurious), warmed up on its
    first scan before timing."""
    from segmenter.evaluation import Tally, evaluate_scan

    res = Results(suite=suite, seed=seed, methods=tuple(methods))
    group: list[Case] = []

    def flush() -> None:
        if not group:
            return
        c0 = group[0]
        for method in methods:
            key = _scene_index(c0.scene), c0.beams, round(c0.spurious * 1000), _method_key(method)
            seg = factory(method, np.random.default_rng([seed, *key]))
            seg(c0.scan.ranges, c0.scan.angles)  # warm-up: caches, first-call costs
            tally = Tally()
            for case in group:
                s = case.scan
                t0 = time.perf_counter()
                lines = seg(s.ranges, s.angles)
                dt = time.perf_counter() - t0
                score = evaluate_scan(lines, s.truth, s.ranges, s.angles)
                tally += score.tally(dt)
                res.scans.append(
                    (
                        method,
                        case.scene,
                        case.beams,
                        case.spurious,
                        case.pose_index,
                        len(score.missed),
                        len(score.false_positives),
                    )
                )
                if progress is not None:
                    progress.step(f"{method} {case.scene} {case.beams} {case.spurious:.0%}")
            for mapping, k in (
                (res.by_config, (method, c0.beams, c0.spurious)),
                (res.by_scene, (method, c0.scene)),
                (res.by_method, method),
            ):
                mapping[k] = mapping.get(k, Tally()) + tally
        group.clear()

    for case in make_cases(suite, seed):
        if group and (case.scene, case.beams, case.spurious) != (
            group[0].scene,
            group[0].beams,
            group[0].spurious,
        ):
            flush()
        group.append(case)
    flush()
    return res


def _scene_index(name: str) -> int:
    from fakesensor.scene import SCENES

    return SCENES.index(name)


def _method_key(method: str) -> int:
    """A stable number per method name (seeds its RNG whatever other methods run)."""
    return zlib.crc32(method.encode())


# --- output ---------------------------------------------------------------------------------


def results_to_dict(res: Results) -> dict[str, Any]:
    """JSON-ready results: the suite, per-config rows, per-scene and per-method totals."""
    s = res.suite
    return {
        "suite": s.name,
        "seed": res.seed,
        "config": {
            "scenes": list(s.scenes),
            "beams": list(s.beams),
            "spurious": list(s.spurious),
            "poses_per_scene": s.poses,
            "clutter_objects": s.clutter,
            "mixed_pixels": s.mixed_pixels,
            "dropout": s.dropout,
            "scans_per_method": s.n_scans,
        },
        "rule": _rule_dict(),
        "methods": list(res.methods),
        "rows": [
            {"method": m, "beams": b, "spurious": sp, **t.to_dict()}
            for (m, b, sp), t in res.by_config.items()
        ],
        "by_scene": [
            {"method": m, "scene": sc, **t.to_dict()} for (m, sc), t in res.by_scene.items()
        ],
        "by_method": [{"method": m, **t.to_dict()} for m, t in res.by_method.items()],
        "targets": check_targets(res),
    }


def _rule_dict() -> dict[str, Any]:
    """The matching rule's numbers; ``extracted`` in the rows counts lines of at least
    ``min_extracted_length`` that are not ``ignored`` (on wall pieces too short or sparse)."""
    from dataclasses import asdict

    from segmenter.evaluation import DEFAULT_RULE

    return asdict(DEFAULT_RULE)


#: Issue 7's accuracy targets for the hybrid: (beams, spurious, TruePos >=, FalsePos <=).
TARGETS: tuple[tuple[int, float, float, float], ...] = (
    (541, 0.02, 0.95, 0.03),
    (271, 0.02, 0.90, 0.05),
    (1081, 0.02, 0.90, 0.05),
    (541, 0.05, 0.90, 0.05),
)


def check_targets(res: Results, method: str = "hybrid") -> list[dict[str, Any]]:
    """Issue 7's targets that this run measured (all scene kinds of the suite together)."""
    out: list[dict[str, Any]] = []
    for beams, sp, tp_min, fp_max in TARGETS:
        t = res.by_config.get((method, beams, sp))
        if t is None:
            continue
        tp, fp = t.true_pos, t.false_pos
        out.append(
            {
                "method": method,
                "beams": beams,
                "spurious": sp,
                "true_pos_min": tp_min,
                "false_pos_max": fp_max,
                "true_pos": None if math.isnan(tp) else tp,
                "false_pos": fp,
                "met": bool(tp >= tp_min and fp <= fp_max),
            }
        )
    return out


_HEAD = (
    f"{'method':<12} {'beams':>8} {'spur':>5} {'TruePos':>7} {'FalsePos':>8} {'ang deg':>7} "
    f"{'off mm':>6} {'paper mm':>8} {'ms/scan':>7} {'expected':>8}"
)


def _row(label: str, beams: str, spur: str, t: Any) -> str:
    def f(v: float, scale: float = 1.0, fmt: str = ".3f") -> str:
        return "-" if math.isnan(v) else format(v * scale, fmt)

    return (
        f"{label:<12} {beams:>8} {spur:>5} {f(t.true_pos):>7} {f(t.false_pos):>8} "
        f"{f(t.angle_error_deg, fmt='.2f'):>7} {f(t.offset_error, 1000, '.1f'):>6} "
        f"{f(t.paper_metric, 1000, '.1f'):>8} {f(t.ms_per_scan, fmt='.2f'):>7} {t.expected:>8}"
    )


def format_results(res: Results) -> str:
    s = res.suite
    lines = [
        f"scanseg eval: suite {s.name!r}, seed {res.seed}: {', '.join(s.scenes)}; "
        f"{s.poses} poses per scene, {s.clutter} clutter objects, mixed pixels "
        f"{'on' if s.mixed_pixels else 'off'}; {s.n_scans} scans per method",
        "",
        _HEAD,
    ]
    for method in res.methods:
        for beams in s.beams:
            for sp in s.spurious:
                t = res.by_config.get((method, beams, sp))
                if t is not None:
                    lines.append(_row(method, str(beams), f"{sp:.0%}", t))
        lines.append("")
    lines.append("totals per method (all beams, all spurious ratios):")
    lines.append(_HEAD)
    for method in res.methods:
        lines.append(_row(method, "all", "all", res.by_method[method]))
    lines.append("")
    lines.append("per scene kind (all beams, all spurious ratios):")
    lines.append(_HEAD.replace("beams", "scene", 1).replace(" spur", "     ", 1))
    for method in res.methods:
        for scene in s.scenes:
            t = res.by_scene.get((method, scene))
            if t is not None:
                lines.append(_row(method, scene, "", t))
    targets = check_targets(res)
    if targets:
        lines.append("")
        lines.append("issue 7 targets (hybrid, all scene kinds together):")
        for g in targets:
            tp = "-" if g["true_pos"] is None else f"{g['true_pos']:.3f}"
            verdict = "met" if g["met"] else "NOT met"
            lines.append(
                f"  {g['beams']:>4} beams, {g['spurious']:.0%} spurious: TruePos {tp} "
                f"(>= {g['true_pos_min']:.2f}), FalsePos {g['false_pos']:.3f} "
                f"(<= {g['false_pos_max']:.2f}): {verdict}"
            )
    return "\n".join(lines)


def worst_scans(res: Results, n: int) -> list[dict[str, Any]]:
    """The ``n`` scans per method with the most misses + false positives (ties: suite order)."""
    out: list[dict[str, Any]] = []
    for method in res.methods:
        rows = [r for r in res.scans if r[0] == method]
        rows.sort(key=lambda r: -(r[5] + r[6]))
        for m, scene, beams, sp, pose, missed, fps in rows[:n]:
            out.append(
                {
                    "method": m,
                    "scene": scene,
                    "beams": beams,
                    "spurious": sp,
                    "walk_index": pose,
                    "missed": missed,
                    "false_positives": fps,
                }
            )
    return out


def format_worst(rows: list[dict[str, Any]]) -> str:
    lines = [
        "worst scans (walk_index: the pose's index on the scene's walk, scene.path()):",
        f"{'method':<12} {'scene':>8} {'beams':>5} {'spur':>5} {'walk_index':>10} "
        f"{'missed':>6} {'false pos':>9}",
    ]
    for r in rows:
        lines.append(
            f"{r['method']:<12} {r['scene']:>8} {r['beams']:>5} {r['spurious']:>5.0%} "
            f"{r['walk_index']:>10} {r['missed']:>6} {r['false_positives']:>9}"
        )
    return "\n".join(lines)


class Progress:
    """A progress bar on ``stream``: one ``\\r`` line on a terminal, else a line every 10 %."""

    def __init__(self, total: int, stream: TextIO, *, width: int = 30) -> None:
        self.total = max(1, total)
        self.stream = stream
        self.width = width
        self.count = 0
        self.tty = bool(getattr(stream, "isatty", lambda: False)())
        self._t0 = time.monotonic()
        self._last_decile = 0
        self._last_draw = 0.0

    def step(self, label: str = "") -> None:
        self.count += 1
        if self.tty:
            now = time.monotonic()
            if now - self._last_draw < 0.1 and self.count < self.total:
                return
            self._last_draw = now
            filled = self.width * self.count // self.total
            bar = "#" * filled + "." * (self.width - filled)
            self.stream.write(f"\r[{bar}] {self.count}/{self.total} {label:<32.32}")
            self.stream.flush()
        else:
            decile = 10 * self.count // self.total
            if decile > self._last_decile:
                self._last_decile = decile
                elapsed = time.monotonic() - self._t0
                self.stream.write(
                    f"eval: {self.count}/{self.total} scans ({10 * decile}%), {elapsed:.1f} s\n"
                )
                self.stream.flush()

    def done(self) -> None:
        if self.tty:
            self.stream.write("\n")
            self.stream.flush()
