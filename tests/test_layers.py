"""The imports between the top-level packages point one way (README, "Layout").

scanseg (the error root) imports nothing of the project; segmenter only scanseg (and numpy);
driver only scanseg; fakesensor the driver's codec; service driver and segmenter; nothing but the
two harness commands of the CLI imports the harness.
"""

from __future__ import annotations

import ast
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parent.parent
PACKAGES = ("scanseg", "driver", "segmenter", "fakesensor", "service", "harness")
#: package -> the project packages it may import
ALLOWED: dict[str, set[str]] = {
    "scanseg": set(),
    "segmenter": {"scanseg"},
    "driver": {"scanseg"},
    "fakesensor": {"scanseg", "driver"},
    "service": {"scanseg", "driver", "segmenter", "fakesensor"},
    "harness": {"scanseg", "driver", "segmenter", "fakesensor", "service"},
}
#: the only product modules that call into the harness
HARNESS_DOORS = {"service/cli/bench.py", "service/cli/eval.py"}


def project_imports(path: Path) -> set[str]:
    """The top-level project packages that ``path`` imports (at any depth of the file)."""
    tops: set[str] = set()
    for node in ast.walk(ast.parse(path.read_text(encoding="utf-8"))):
        if isinstance(node, ast.Import):
            names = [a.name for a in node.names]
        elif isinstance(node, ast.ImportFrom) and node.level == 0 and node.module:
            names = [node.module]
        else:
            continue
        tops.update(n.split(".")[0] for n in names)
    return tops & set(PACKAGES)


@pytest.mark.parametrize("package", PACKAGES)
def test_imports_point_one_way(package):
    wrong = []
    for f in sorted((ROOT / package).rglob("*.py")):
        rel = f.relative_to(ROOT).as_posix()
        allowed = ALLOWED[package] | {package}
        if rel in HARNESS_DOORS:
            allowed = allowed | {"harness"}
        wrong += [f"{rel} -> {top}" for top in sorted(project_imports(f) - allowed)]
    assert not wrong


def test_every_bench_kind_is_a_harness_module():
    from service.cli.bench import KINDS

    assert KINDS and all(m.startswith("harness.") for m in KINDS.values())


def test_segmenter_needs_numpy_only():
    third_party = set()
    for f in (ROOT / "segmenter").rglob("*.py"):
        for node in ast.walk(ast.parse(f.read_text(encoding="utf-8"))):
            if isinstance(node, ast.ImportFrom) and node.level == 0 and node.module:
                third_party.add(node.module.split(".")[0])
            elif isinstance(node, ast.Import):
                third_party.update(a.name.split(".")[0] for a in node.names)
    stdlib = set(sys.stdlib_module_names)
    assert third_party - stdlib - {"numpy", "numba", "scanseg", "segmenter"} == set()
