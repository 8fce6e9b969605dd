"""The evaluation suite of ``scanseg eval``: every segmentation method against ground truth.

A suite is drawn with the randomised scene generator (:mod:`harness.scenes`, on the fake
sensor's scene model): ``per_kind`` scenes of every kind, each with its own sizes, furniture,
clutter density, range noise (8-20 mm), mixed-pixel share and dark wall stretches, seen from
``poses`` poses, at 271, 541 and 1081 beams and 0, 2, 5 and 10 % spurious returns (the same
poses and noise draws for every beam count and spurious ratio, so configurations compare).

Two sets with disjoint seeds: the *tuning* set (defaults are chosen on it) and the *validation*
set (only reported). Every random draw of a set comes from a seed stream that starts with the
set's id (:data:`SETS`), so no scene, pose or noise draw is shared. Every method of
:data:`segmenter.METHODS` (or the ``--method`` ones) segments every scan, with ``--param``
overrides; the matching rule and metrics are those of :mod:`harness.evaluation`. Deterministic
for ``--seed``.

Output per set: a table method x beams x spurious -> TruePos, FalsePos, angle and offset errors of
the matches, the paper metric, ms per scan (the segmenter only, mean, one thread); totals per
method and per method x scene kind; issue 19's targets per beam count and spurious ratio with the
worst kind's FalsePos. ``--real FILE`` adds lines per scan and persistence on real captures
(:mod:`harness.real_eval`). ``--json`` prints one JSON object (both sets) instead. A progress bar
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

from harness.real_eval import RealResult, evaluate_sequence, format_real
from harness.scenes import DEFAULT_VARIATION, KINDS, Variation
from scanseg.errors import ConfigError


@dataclass(frozen=True)
class Suite:
    """What to evaluate: scene kinds x ``per_kind`` drawn scenes x ``poses`` poses, at every beam
    count and spurious ratio."""

    name: str
    scenes: tuple[str, ...] = KINDS  # scene kinds
    beams: tuple[int, ...] = (271, 541, 1081)
    spurious: tuple[float, ...] = (0.0, 0.02, 0.05, 0.10)
    per_kind: int = 6  # scenes drawn per kind
    poses: int = 3  # poses per scene
    variation: Variation = DEFAULT_VARIATION
    description: str = ""

    @property
    def n_scans(self) -> int:
        """Scans per method and set."""
        n = len(self.scenes) * self.per_kind * self.poses
        return n * len(self.beams) * len(self.spurious)


SUITES: dict[str, Suite] = {
    "default": Suite(
        "default", description="9 kinds x 6 scenes x 3 poses x 3 beam counts x 4 spurious ratios"
    ),
    "full": Suite("full", per_kind=12, poses=4, description="as default, 12 scenes x 4 poses"),
    "quick": Suite(
        "quick",
        beams=(271, 541),
        spurious=(0.02, 0.05),
        per_kind=2,
        poses=2,
        description="a quick look: 2 beam counts x 2 spurious ratios, 2 scenes x 2 poses per kind",
    ),
}

#: The two sets and their ids, the first number of every seed stream of the set.
SETS: dict[str, int] = {"tuning": 1, "validation": 2}

_BEAMS_TO_STEP = {271: 1.0, 541: 0.5, 1081: 0.25}
#: Seed streams: (set id, seed, purpose, ...); purposes keep the streams of one set apart too.
_SCENE, _NOISE, _SEGMENTER = 0, 1, 2


@dataclass(frozen=True, eq=False)
class Case:
    """One synthetic scan of the suite, with its configuration."""

    scene: str  # the scene kind
    beams: int
    spurious: float
    pose_index: int  # the pose's index among the scene's poses
    scan: Any  # fakesensor.scene.SyntheticScan
    set_name: str = "tuning"
    scene_index: int = 0  # which drawn scene of the kind
    noise_seed: tuple[int, ...] = ()  # the simulator's seed stream (without the scan index)


@dataclass
class Results:
    """Tallies of one set by (method, beams, spurious), (method, scene kind), method and
    (method, beams, spurious, scene kind)."""

    suite: Suite
    seed: int
    methods: tuple[str, ...]
    set_name: str = "tuning"
    params: dict[str, float | int] = field(default_factory=dict)
    by_config: dict[tuple[str, int, float], Any] = field(default_factory=dict)
    by_scene: dict[tuple[str, str], Any] = field(default_factory=dict)
    by_method: dict[str, Any] = field(default_factory=dict)
    by_config_scene: dict[tuple[str, int, float, str], Any] = field(default_factory=dict)
    #: per scan: (method, kind, scene index, beams, spurious, pose index, missed, false pos.)
    scans: list[tuple[str, str, int, int, float, int, int, int]] = field(default_factory=list)


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument(
        "--suite",
        default="default",
        choices=sorted(SUITES),
        help="size of the suite (default: default = 9 kinds x 6 scenes x 3 poses x 271/541/1081 "
        "beams x 0/2/5/10 %% spurious; quick; full = 12 scenes x 4 poses)",
    )
    parser.add_argument(
        "--set",
        dest="sets",
        default="both",
        choices=("tuning", "validation", "both", "none"),
        help="which set: tuning (choose defaults on it), validation (report only), both "
        "(default: the tuning table, then the validation table), none (only --real)",
    )
    parser.add_argument("--json", action="store_true", help="print one JSON object")
    repeatable = _repeatable_adder(parser)
    repeatable(
        "--method", "NAME", str, "evaluate only this method (repeatable; default: every method)"
    )
    repeatable(
        "--param",
        "NAME=VALUE",
        str,
        "a segmenter parameter for every method (repeatable; see segmenter.params.Params)",
    )
    parser.add_argument("--seed", type=int, default=0, help="seed of scenes, noise and RANSAC")
    parser.add_argument(
        "--poses", type=int, default=None, help="poses per scene (default: the suite's)"
    )
    parser.add_argument(
        "--per-kind", type=int, default=None, help="scenes per kind (default: the suite's)"
    )
    repeatable("--scene", "KIND", str, f"only this scene kind (repeatable: {', '.join(KINDS)})")
    repeatable(
        "--step",
        "DEG",
        float,
        "only scans at this angular step (repeatable: 1 = 271, 0.5 = 541, 0.25 = 1081 beams)",
    )
    repeatable(
        "--spurious",
        "RATIO",
        float,
        "spurious-return ratios to use instead of the suite's (repeatable, 0..1)",
    )
    parser.add_argument(
        "--worst",
        type=int,
        default=0,
        metavar="N",
        help="also list the N scans per method and set with the most misses + false positives",
    )
    repeatable(
        "--real",
        "FILE",
        str,
        "also measure lines per scan and scan-to-scan persistence on this capture "
        "(repeatable; e.g. tests/data/sick_scan_xd__20210302_lms511.pcapng.json)",
    )


def _repeatable_adder(
    parser: argparse.ArgumentParser,
) -> Callable[[str, str, Callable[[str], Any], str], None]:
    """``add(flag, metavar, type, help)``: an option that may be given several times; its
    values in a list (``None`` when never given)."""

    def add(flag: str, metavar: str, kind: Callable[[str], Any], help: str) -> None:
        parser.add_argument(
            flag, action="append", type=kind, default=None, metavar=metavar, help=help
        )

    return add


def parse_params(items: Sequence[str] | None) -> dict[str, float | int]:
    """``["NAME=VALUE", ...]`` -> segmenter parameters, typed as :class:`segmenter.params.Params`
    declares them; a :class:`ConfigError` for a malformed item, an unknown name or a bad value."""
    from dataclasses import fields

    from segmenter.errors import SegmenterError
    from segmenter.params import Params

    kinds = {f.name: f.type for f in fields(Params)}
    out: dict[str, float | int] = {}
    for item in items or ():
        name, sep, text = item.partition("=")
        name, text = name.strip(), text.strip()
        if not sep or not name or not text:
            raise ConfigError(f"--param wants NAME=VALUE, got {item!r}")
        if name not in kinds:
            raise ConfigError(
                f"unknown segmenter parameter {name!r}; known: {', '.join(sorted(kinds))}"
            )
        try:
            value: float | int = int(text) if kinds[name] in (int, "int") else float(text)
        except ValueError:
            want = "an integer" if kinds[name] in (int, "int") else "a number"
            raise ConfigError(f"--param {name} wants {want}, got {text!r}") from None
        out[name] = value
    try:
        Params.from_kwargs(**out)
    except SegmenterError as exc:
        raise ConfigError(f"--param: {exc}") from None
    return out


def run(args: argparse.Namespace) -> int:
    import segmenter  # lazy: only this command needs the segmenters

    methods = tuple(dict.fromkeys(args.method)) if args.method else tuple(segmenter.METHODS)
    unknown = [m for m in methods if m not in segmenter.METHODS]
    if unknown:
        raise ConfigError(f"unknown method {unknown[0]!r}; methods: {', '.join(segmenter.METHODS)}")
    if args.seed < 0:
        raise ConfigError(f"--seed must be >= 0, got {args.seed}")
    params = parse_params(args.param)
    suite = _configure(SUITES[args.suite], args)
    set_names = _set_names(args.sets)
    if not set_names and not args.real:
        raise ConfigError("--set none measures nothing without --real FILE")

    def factory(method: str, rng: np.random.Generator | int) -> Callable:
        return segmenter.make_segmenter(method, rng=rng, **params)

    progress = Progress(len(methods) * suite.n_scans * len(set_names), sys.stderr)
    results = [
        run_suite(
            suite, methods, factory, seed=args.seed, progress=progress, set_name=n, params=params
        )
        for n in set_names
    ]
    progress.done()
    real = [
        _real_capture(path, method, factory, args.seed)
        for path in args.real or ()
        for method in methods
    ]
    if args.json:
        doc = suite_to_dict(suite, args.seed, methods, params)
        doc["sets"] = {}
        for res in results:
            d = results_to_dict(res)
            if args.worst:
                d["worst"] = worst_scans(res, args.worst)
            doc["sets"][res.set_name] = d
        if real:
            doc["real"] = [r.to_dict() for r in real]
        print(json.dumps(doc, indent=1))
    else:
        blocks = []
        for res in results:
            text = format_results(res)
            if args.worst:
                text += "\n\n" + format_worst(worst_scans(res, args.worst))
            blocks.append(text)
        if real:
            blocks.append(format_real(real))
        print("\n\n".join(blocks))
    return 0


def _set_names(choice: str) -> tuple[str, ...]:
    return {"both": ("tuning", "validation"), "none": ()}.get(choice, (choice,))


def _real_capture(path: str, method: str, factory: Callable, seed: int) -> RealResult:
    """Lines per scan and persistence of ``method`` on the capture ``path`` (native
    resolution; one segmenter for the whole capture, as ``scanseg segment`` runs it; the
    logged poses, if any, for persistence in motion)."""
    from driver.captures import read_laser_scans

    seg = factory(method, seed)  # the base seed itself: the lines of `scanseg segment --seed`
    scans = ((s.ranges, s.angles, s.pose) for s in read_laser_scans(path))
    return evaluate_sequence(scans, seg, file=path, method=method)


def _configure(suite: Suite, args: argparse.Namespace) -> Suite:
    """The suite narrowed or changed by --poses, --per-kind, --scene, --step, --spurious."""
    if args.poses is not None:
        if args.poses < 1:
            raise ConfigError(f"--poses must be >= 1, got {args.poses}")
        suite = replace(suite, poses=args.poses)
    if getattr(args, "per_kind", None) is not None:
        if args.per_kind < 1:
            raise ConfigError(f"--per-kind must be >= 1, got {args.per_kind}")
        suite = replace(suite, per_kind=args.per_kind)
    if args.scene:
        bad = [n for n in args.scene if n not in suite.scenes]
        if bad:
            raise ConfigError(f"unknown scene kind {bad[0]!r}; kinds: {', '.join(suite.scenes)}")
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


def seed_stream(set_name: str, seed: int, purpose: int, *rest: int) -> tuple[int, ...]:
    """The seed stream of one draw: ``(set id, seed, purpose, *rest)``. Streams of different
    sets differ in their first number, so the two sets share no draw."""
    if set_name not in SETS:
        raise ConfigError(f"unknown set {set_name!r}; sets: {', '.join(SETS)}")
    return (SETS[set_name], seed, purpose, *rest)


def make_cases(suite: Suite, seed: int = 0, set_name: str = "tuning") -> Iterator[Case]:
    """The suite's scans of one set: kind by kind, scene by scene, then beams, then spurious
    ratio, then pose."""
    from fakesensor.scene import BeamGeometry
    from harness.scenes import KINDS, generate_scene

    for kind in suite.scenes:
        k = KINDS.index(kind)  # seeded by the kind's own index: the same whatever else is chosen
        for j in range(suite.per_kind):
            rng = np.random.default_rng(seed_stream(set_name, seed, _SCENE, k, j))
            g = generate_scene(
                kind, rng, n_poses=suite.poses, variation=suite.variation, name=f"{kind}-{j}"
            )
            noise = seed_stream(set_name, seed, _NOISE, k, j)
            for beams in suite.beams:
                geometry = BeamGeometry.lms100(_BEAMS_TO_STEP[beams])
                for spurious in suite.spurious:
                    sim = g.simulator(geometry, spurious=spurious, seed=_stream_int(noise))
                    for i in range(suite.poses):
                        yield Case(kind, beams, spurious, i, sim.scan(i), set_name, j, noise)


def _stream_int(stream: tuple[int, ...]) -> int:
    """One integer for a stream of small non-negative numbers (the simulator's seed): each
    number in 32 bits, so different streams give different integers."""
    out = 0
    for v in stream:
        if not 0 <= v < 1 << 32:
            raise ConfigError(f"seed stream numbers must be in [0, 2**32), got {v}")
        out = (out << 32) | v
    return out


def run_suite(
    suite: Suite,
    methods: Sequence[str],
    factory: Callable[[str, np.random.Generator], Callable],
    *,
    seed: int = 0,
    progress: Progress | None = None,
    set_name: str = "tuning",
    params: dict[str, float | int] | None = None,
) -> Results:
    """Segment every scan of one set of ``suite`` with every method (``factory(method, rng)``
    makes the segmenter) and score it. One segmenter per (method, scene, beams, spurious), warmed
    up on its first scan before timing. ``params`` is only recorded (the factory applies it)."""
    from harness.evaluation import Tally, evaluate_scan

    res = Results(
        suite=suite, seed=seed, methods=tuple(methods), set_name=set_name, params=dict(params or {})
    )
    group: list[Case] = []

    def flush() -> None:
        if not group:
            return
        c0 = group[0]
        for method in methods:
            key = (
                _kind_index(c0.scene),
                c0.scene_index,
                c0.beams,
                round(c0.spurious * 1000),
                _method_key(method),
            )
            seg = factory(
                method, np.random.default_rng(seed_stream(set_name, seed, _SEGMENTER, *key))
            )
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
                        case.scene_index,
                        case.beams,
                        case.spurious,
                        case.pose_index,
                        len(score.missed),
                        len(score.false_positives),
                    )
                )
                if progress is not None:
                    progress.step(f"{set_name} {method} {case.scene} {case.beams}")
            for mapping, k in (
                (res.by_config, (method, c0.beams, c0.spurious)),
                (res.by_scene, (method, c0.scene)),
                (res.by_method, method),
                (res.by_config_scene, (method, c0.beams, c0.spurious, c0.scene)),
            ):
                mapping[k] = mapping.get(k, Tally()) + tally
        group.clear()

    def same_group(a: Case, b: Case) -> bool:
        return (a.scene, a.scene_index, a.beams, a.spurious) == (
            b.scene,
            b.scene_index,
            b.beams,
            b.spurious,
        )

    for case in make_cases(suite, seed, set_name):
        if group and not same_group(case, group[0]):
            flush()
        group.append(case)
    flush()
    return res


def _kind_index(name: str) -> int:
    from harness.scenes import KINDS

    return KINDS.index(name)


def _method_key(method: str) -> int:
    """A stable number per method name (seeds its RNG whatever other methods run)."""
    return zlib.crc32(method.encode())


# --- output ---------------------------------------------------------------------------------


def suite_to_dict(
    suite: Suite, seed: int, methods: Sequence[str], params: dict[str, float | int]
) -> dict[str, Any]:
    """JSON-ready description of a run: the suite, the seed, the rule, methods and parameters."""
    from dataclasses import asdict

    return {
        "suite": suite.name,
        "seed": seed,
        "config": {
            "scenes": list(suite.scenes),
            "beams": list(suite.beams),
            "spurious": list(suite.spurious),
            "scenes_per_kind": suite.per_kind,
            "poses_per_scene": suite.poses,
            "variation": asdict(suite.variation),
            "scans_per_method": suite.n_scans,
        },
        "rule": _rule_dict(),
        "methods": list(methods),
        "params": dict(params),
    }


def results_to_dict(res: Results) -> dict[str, Any]:
    """JSON-ready results of one set: per-config rows, per-scene and per-method totals, the
    per-config rows of every scene kind, the targets."""
    return {
        "set": res.set_name,
        "rows": [
            {"method": m, "beams": b, "spurious": sp, **t.to_dict()}
            for (m, b, sp), t in res.by_config.items()
        ],
        "by_scene": [
            {"method": m, "scene": sc, **t.to_dict()} for (m, sc), t in res.by_scene.items()
        ],
        "by_method": [{"method": m, **t.to_dict()} for m, t in res.by_method.items()],
        "by_config_scene": [
            {"method": m, "beams": b, "spurious": sp, "scene": sc, **t.to_dict()}
            for (m, b, sp, sc), t in res.by_config_scene.items()
        ],
        "targets": check_targets(res),
    }


def _rule_dict() -> dict[str, Any]:
    """The matching rule's numbers; ``extracted`` in the rows counts lines of at least
    ``min_extracted_length`` that are not ``ignored`` (on wall pieces too short or sparse)."""
    from dataclasses import asdict

    from harness.evaluation import DEFAULT_RULE

    return asdict(DEFAULT_RULE)


#: Issue 19's targets for the hybrid, all kinds together: (beams, spurious, TruePos >=,
#: FalsePos <=); and no kind's FalsePos above :data:`KIND_FALSE_POS_MAX` in any of these rows.
TARGETS: tuple[tuple[int, float, float, float], ...] = tuple(
    (beams, sp, tp, fp)
    for sp, tp, fp in ((0.02, 0.95, 0.03), (0.05, 0.90, 0.05))
    for beams in (271, 541, 1081)
)
KIND_FALSE_POS_MAX = 0.06


def check_targets(res: Results, method: str = "hybrid") -> list[dict[str, Any]]:
    """Issue 19's targets that this set measured (all scene kinds of the suite together), each
    with the worst kind's FalsePos in that row."""
    out: list[dict[str, Any]] = []
    for beams, sp, tp_min, fp_max in TARGETS:
        t = res.by_config.get((method, beams, sp))
        if t is None:
            continue
        kinds = {
            sc: k.false_pos
            for (m, b, p, sc), k in res.by_config_scene.items()
            if (m, b, p) == (method, beams, sp)
        }
        worst = max(kinds, key=lambda sc: kinds[sc])
        tp, fp = t.true_pos, t.false_pos
        out.append(
            {
                "method": method,
                "beams": beams,
                "spurious": sp,
                "true_pos_min": tp_min,
                "false_pos_max": fp_max,
                "kind_false_pos_max": KIND_FALSE_POS_MAX,
                "true_pos": None if math.isnan(tp) else tp,
                "false_pos": fp,
                "worst_kind": worst,
                "worst_kind_false_pos": kinds[worst],
                "met": bool(tp >= tp_min and fp <= fp_max and kinds[worst] <= KIND_FALSE_POS_MAX),
            }
        )
    return out


_HEAD = (
    f"{'method':<12} {'beams':>13} {'spur':>5} {'TruePos':>7} {'FalsePos':>8} {'ang deg':>7} "
    f"{'off mm':>6} {'paper mm':>8} {'ms/scan':>7} {'expected':>8}"
)


def _row(label: str, beams: str, spur: str, t: Any) -> str:
    def f(v: float, scale: float = 1.0, fmt: str = ".3f") -> str:
        return "-" if math.isnan(v) else format(v * scale, fmt)

    return (
        f"{label:<12} {beams:>13} {spur:>5} {f(t.true_pos):>7} {f(t.false_pos):>8} "
        f"{f(t.angle_error_deg, fmt='.2f'):>7} {f(t.offset_error, 1000, '.1f'):>6} "
        f"{f(t.paper_metric, 1000, '.1f'):>8} {f(t.ms_per_scan, fmt='.2f'):>7} {t.expected:>8}"
    )


def format_results(res: Results) -> str:
    """One set's tables: per config, per method, per scene kind, the targets."""
    s = res.suite
    params = ", ".join(f"{k}={v}" for k, v in res.params.items()) or "defaults"
    lines = [
        f"== {res.set_name} set == scanseg eval: suite {s.name!r}, seed {res.seed}, "
        f"parameters: {params}",
        f"{len(s.scenes)} kinds ({', '.join(s.scenes)}) x {s.per_kind} scenes x {s.poses} poses; "
        f"{s.n_scans} scans per method",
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
    lines.append(_HEAD.replace("   beams", "   scene", 1).replace(" spur", "     ", 1))
    for method in res.methods:
        for scene in s.scenes:
            t = res.by_scene.get((method, scene))
            if t is not None:
                lines.append(_row(method, scene, "", t))
    targets = check_targets(res)
    if targets:
        lines.append("")
        lines.append(
            f"issue 19 targets ({res.set_name} set, hybrid, all kinds together; "
            f"no kind's FalsePos above {KIND_FALSE_POS_MAX:.2f}):"
        )
        for g in targets:
            tp = "-" if g["true_pos"] is None else f"{g['true_pos']:.3f}"
            verdict = "met" if g["met"] else "NOT met"
            lines.append(
                f"  {g['beams']:>4} beams, {g['spurious']:>3.0%} spurious: TruePos {tp} "
                f"(>= {g['true_pos_min']:.2f}), FalsePos {g['false_pos']:.3f} "
                f"(<= {g['false_pos_max']:.2f}), worst kind {g['worst_kind']} "
                f"{g['worst_kind_false_pos']:.3f}: {verdict}"
            )
    return "\n".join(lines)


def worst_scans(res: Results, n: int) -> list[dict[str, Any]]:
    """The ``n`` scans per method with the most misses + false positives (ties: suite order)."""
    out: list[dict[str, Any]] = []
    for method in res.methods:
        rows = [r for r in res.scans if r[0] == method]
        rows.sort(key=lambda r: -(r[6] + r[7]))
        for m, scene, j, beams, sp, pose, missed, fps in rows[:n]:
            out.append(
                {
                    "method": m,
                    "set": res.set_name,
                    "scene": scene,
                    "scene_index": j,
                    "beams": beams,
                    "spurious": sp,
                    "pose_index": pose,
                    "missed": missed,
                    "false_positives": fps,
                }
            )
    return out


def format_worst(rows: list[dict[str, Any]]) -> str:
    lines = [
        "worst scans (scene: kind-index of the drawn scene; pose: index among its poses):",
        f"{'method':<12} {'scene':>16} {'beams':>5} {'spur':>5} {'pose':>4} "
        f"{'missed':>6} {'false pos':>9}",
    ]
    for r in rows:
        lines.append(
            f"{r['method']:<12} {r['scene'] + '-' + str(r['scene_index']):>16} {r['beams']:>5} "
            f"{r['spurious']:>5.0%} {r['pose_index']:>4} {r['missed']:>6} "
            f"{r['false_positives']:>9}"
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
