"""The compiled kernel: the same lines as its source run as plain Python, its draws, its cache.

The comparison runs the scans in a subprocess with ``NUMBA_DISABLE_JIT=1`` (numba reads it at
import) and compares every float of every line exactly.
"""

from __future__ import annotations

import json
import os
import shutil
import subprocess
import sys
from pathlib import Path

import numba
import numpy as np

import segmenter
from scanseg import jit
from segmenter.draws import new_state, uniforms

ROOT = Path(__file__).resolve().parents[2]
JIT_METHODS = ("hybrid", "split", "split-merge")


def dump() -> str:
    """Lines of 3 scene scans (5 % spurious) per beam count and method, and 8 draws, as JSON."""
    from harness.bench.segment import scene_scans

    out: dict[str, object] = {"draws": uniforms(new_state(7), 8).tolist()}
    for method in JIT_METHODS:
        for n in (271, 541, 1081):
            seg = segmenter.make_segmenter(method, rng=3)
            scans = scene_scans(n, 3, spurious=0.05)
            out[f"{method}/{n}"] = [[ln.to_dict() for ln in seg(r, a)] for r, a in scans]
    # descending angles, float32 ranges, and shuffled angles (no gap tables: sines per scan)
    r, a = scene_scans(541, 1, spurious=0.05)[0]
    shuffled = np.random.default_rng(0).permutation(a.shape[0])
    for name, (rr, aa) in {
        "down": (r[::-1], a[::-1]),
        "float32": (r.astype(np.float32), a),
        "shuffled": (r[shuffled], a[shuffled]),
    }.items():
        out[name] = [ln.to_dict() for ln in segmenter.make_segmenter(rng=3)(rr, aa)]
    return json.dumps(out)


def test_compiled_kernel_gives_the_lines_of_its_plain_python_source() -> None:
    env = {**os.environ, "NUMBA_DISABLE_JIT": "1"}
    code = "from tests.segmenter.test_kernel import dump; print(dump())"
    plain = subprocess.run(
        [sys.executable, "-c", code], cwd=ROOT, env=env, capture_output=True, text=True, timeout=90
    )
    assert plain.returncode == 0, plain.stderr
    assert segmenter.kernel.hybrid_scan.signatures  # compiled here
    want = json.loads(plain.stdout)
    got = json.loads(dump())
    assert got.keys() == want.keys()
    for key in got:
        assert got[key] == want[key], key
    assert sum(len(lines) for k in got if "/" in k for lines in got[k]) > 100
    assert got["down"] and got["float32"]


def test_draws_are_splitmix64() -> None:
    mask = (1 << 64) - 1
    x, want = 5, []
    for _ in range(4):
        x = (x + 0x9E3779B97F4A7C15) & mask
        z = ((x ^ (x >> 30)) * 0xBF58476D1CE4E5B9) & mask
        z = ((z ^ (z >> 27)) * 0x94D049BB133111EB) & mask
        want.append(((z ^ (z >> 31)) >> 11) / 2.0**53)
    state = new_state(5)
    assert uniforms(state, 3).tolist() + uniforms(state, 1).tolist() == want


def test_cache_falls_back_to_a_private_temporary_directory(tmp_path: Path, monkeypatch) -> None:
    monkeypatch.setattr(numba.config, "CACHE_DIR", "")
    # paths under a regular file cannot be made, not even by root: an unwritable install
    blocked = tmp_path / "file"
    blocked.write_text("")
    private = jit.private_tmp(tmp_path)
    assert private.name == f"scanseg-numba-{os.getuid()}"
    assert jit.cache_location(blocked / "pkg", blocked / "user", tmp_path) == private
    assert private.stat().st_mode & 0o777 == 0o700
    assert jit.cache_location(tmp_path / "pkg", blocked / "u", tmp_path) == tmp_path / "pkg"
    assert jit.cache_location(blocked / "pkg", tmp_path / "u", tmp_path) == tmp_path / "u"
    # another user's (or a group-writable) directory is never used: a cache holds pickles
    other = tmp_path / "other"
    other.mkdir()
    jit.private_tmp(other).mkdir()
    os.chmod(jit.private_tmp(other), 0o777)
    assert jit.cache_location(blocked / "pkg", blocked / "user", other) is None
    assert jit.cache_location(blocked / "pkg", blocked / "user", blocked) is None
    monkeypatch.setattr(numba.config, "CACHE_DIR", str(tmp_path / "mine"))
    assert jit.cache_location(blocked / "pkg", blocked / "user", blocked) == tmp_path / "mine"


def test_read_only_install_caches_in_the_fallback_and_any_module_change_recompiles(
    tmp_path: Path,
) -> None:
    # a copy of the package whose __pycache__ cannot be made, no user cache, a private TMPDIR
    site = tmp_path / "site"
    for pkg in ("segmenter", "scanseg"):
        shutil.copytree(ROOT / pkg, site / pkg, ignore=shutil.ignore_patterns("__pycache__"))
    (site / "segmenter" / "__pycache__").write_text("")
    blocked = tmp_path / "file"
    blocked.write_text("")
    tmp = tmp_path / "tmp"
    tmp.mkdir()
    env = {k: v for k, v in os.environ.items() if not k.startswith("NUMBA_")}
    env.update(
        PYTHONPATH=str(site), XDG_CACHE_HOME=str(blocked), HOME=str(blocked), TMPDIR=str(tmp)
    )
    code = (
        "import segmenter, segmenter.draws as d, scanseg.jit as j, pathlib; "
        f"assert segmenter.__file__.startswith({str(site)!r}), segmenter.__file__; "
        "u = d.uniforms(d.new_state(1), 2).tolist(); "
        "p = pathlib.Path(segmenter.__file__).resolve().parent; "
        "print(j.caches(p), j.cache_location(p / '__pycache__'), "
        "sum(d.uniforms.stats.cache_hits.values()), u)"
    )

    def run() -> list[str]:
        out = subprocess.run(
            [sys.executable, "-c", code],
            cwd=tmp,
            env=env,
            capture_output=True,
            text=True,
            timeout=90,
        )
        assert out.returncode == 0, out.stderr
        return out.stdout.split(maxsplit=3)

    first, second = run(), run()  # compiled and cached, then loaded from the cache
    assert first[:2] == ["True", str(jit.private_tmp(tmp))]
    assert [first[2], second[2]] == ["0", "1"]
    assert first[3] == second[3]
    assert list(jit.private_tmp(tmp).rglob("draws.uniforms-*.nbi"))
    # another module of the package changed: the cached uniforms is stale (kernels inline
    # functions of other modules), so it is compiled again
    with (site / "segmenter" / "fit.py").open("a") as f:
        f.write("# changed\n")
    assert run()[2] == "0"


def test_warm_compiles_every_kernel() -> None:
    assert segmenter.warm(segmenter.METHODS) >= 0.0
    assert segmenter.kernel.hybrid_scan.signatures and segmenter.kernel.split_scan.signatures


def test_every_parameter_slot_is_filled_once() -> None:
    from segmenter import kernel as k
    from segmenter.params import Params

    slots = [i for i, _ in k._AS_IS] + [k.P_LAM, k.P_N_MIN, k.P_TRIALS, k.P_MERGE_GAP_BEAMS]
    slots += [k.P_TRIM_REACH, k.P_SIN_GRAZING]
    assert sorted(slots) == list(range(k.P_TOL))
    a = k.param_array(Params(), 8, 2, 7, 8)
    assert a.shape == (k.N_PARAMS,) and np.all(np.isfinite(a)) and not a.flags.writeable


def test_the_kernels_release_the_gil() -> None:
    for fn in (segmenter.kernel.hybrid_scan, segmenter.kernel.split_scan):
        assert fn.targetoptions["nogil"] is True
        assert (type(fn._cache).__name__ == "FunctionCache") is jit.caches(ROOT / "segmenter")


def test_a_base_seed_beyond_64_bits_is_taken_modulo_2_to_the_32() -> None:
    from harness.bench.segment import scene_scans

    r, a = scene_scans(541, 1, spurious=0.05)[0]
    big = [ln.to_dict() for ln in segmenter.make_segmenter(seed=2**70 + 5)(r, a)]
    assert big == [ln.to_dict() for ln in segmenter.make_segmenter(seed=5)(r, a)]
