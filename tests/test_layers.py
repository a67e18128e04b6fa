"""The import graph keeps the layers of docs/design.md: no package imports a higher layer, no
library module imports a job, and there is no import circle between packages."""

from __future__ import annotations

import ast
from pathlib import Path

import pytest

PKG = Path(__file__).resolve().parents[1] / "nser"

# docs/design.md, "Layers": a package may import its own layer and the layers below
LAYERS = {
    "core": 0,
    "geometry": 1,
    "ibvs": 1,
    "sim": 2,
    "data": 2,
    "models": 3,
    "deploy": 3,
    "render": 3,
    "perception": 4,
    "report": 5,
    "flight": 6,
    "training": 6,
    "app": 7,
}
ROOT_LOW = {"nser", "nser._offline"}  # the package itself and its offline guard: layer 0
JOB_LAYER = 8  # nser/<job>.py


def _module(path: Path) -> str:
    parts = path.relative_to(PKG.parent).with_suffix("").parts
    return ".".join(parts[:-1] if parts[-1] == "__init__" else parts)


def _layer(module: str) -> int | None:
    if module in ROOT_LOW:
        return 0
    parts = module.split(".")
    if len(parts) >= 2 and parts[1] in LAYERS:
        return LAYERS[parts[1]]
    if len(parts) == 2 and (PKG / f"{parts[1]}.py").is_file():
        return JOB_LAYER
    return None


def _imports(path: Path) -> list[tuple[int, str]]:
    out = []
    for node in ast.walk(ast.parse(path.read_text())):
        if isinstance(node, ast.ImportFrom) and node.module and node.level == 0:
            if node.module == "nser":  # from nser import x: the submodules named
                out += [(node.lineno, f"nser.{a.name}") for a in node.names]
            elif node.module.startswith("nser."):
                out.append((node.lineno, node.module))
        elif isinstance(node, ast.Import):
            out += [(node.lineno, a.name) for a in node.names if a.name.startswith("nser")]
    return out


SOURCES = sorted(p for p in PKG.rglob("*.py") if "conf" not in p.relative_to(PKG).parts)


def test_every_package_has_a_layer():
    unknown = {
        _module(p).split(".")[1] for p in SOURCES if p.parent != PKG and _layer(_module(p)) is None
    }
    assert not unknown, f"packages without a layer in docs/design.md: {sorted(unknown)}"
    roots = [p.name for p in SOURCES if p.parent == PKG and p.stem not in ("__init__", "_offline")]
    assert all(_layer(f"nser.{Path(r).stem}") == JOB_LAYER for r in roots)


@pytest.mark.parametrize("path", SOURCES, ids=lambda p: str(p.relative_to(PKG)))
def test_no_import_runs_up_a_layer(path):
    here = _layer(_module(path))
    bad = []
    for line, target in _imports(path):
        there = _layer(target)
        if there is not None and here is not None and there > here:
            bad.append(
                f"{path.relative_to(PKG.parent)}:{line} imports {target} (layer {there} > {here})"
            )
    assert not bad, "\n".join(bad)


def test_no_circle_between_packages():
    edges: dict[str, set[str]] = {}
    for path in SOURCES:
        mod = _module(path)
        if mod.count(".") < 1 or _layer(mod) == JOB_LAYER:
            continue
        src = mod.split(".")[1] if path.parent != PKG else mod
        for _, target in _imports(path):
            parts = target.split(".")
            if len(parts) >= 2 and parts[1] in LAYERS and parts[1] != src:
                edges.setdefault(src, set()).add(parts[1])

    def reach(a: str, seen: set[str]) -> set[str]:
        for b in edges.get(a, ()):
            if b not in seen:
                seen.add(b)
                reach(b, seen)
        return seen

    circles = sorted(a for a in edges if a in reach(a, set()))
    assert not circles, f"packages on an import circle: {circles} ({edges})"


def test_no_job_imports_another_job():
    """Jobs are thin entry points: what two of them share lives in a package (nser.app)."""
    jobs = [p for p in SOURCES if p.parent == PKG and _layer(f"nser.{p.stem}") == JOB_LAYER]
    bad = [
        f"{p.name}:{line} imports {target}"
        for p in jobs
        for line, target in _imports(p)
        if _layer(target) == JOB_LAYER and target != f"nser.{p.stem}"
    ]
    assert not bad, "\n".join(bad)
