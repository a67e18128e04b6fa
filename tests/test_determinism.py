"""Reruns are bit for bit: the same config and seed give the same flight logs, teacher data and
``metrics.json``, whatever the number of worker processes. Wall-clock columns of the flight
logs (``WALL_CLOCK_COLUMNS``: the controller's measured time) are the documented exception."""

from __future__ import annotations

import csv
import io
from pathlib import Path

import pandas as pd
import pytest
from conftest import CONF, run_job
from hydra import compose, initialize_config_dir
from omegaconf import OmegaConf

from nser.flight.loop import FlightOptions, fly
from nser.flight.session import build_session
from nser.report.metrics import WALL_CLOCK_COLUMNS

TINY = ["camera.width=160", "camera.height=90"]


def without_wall_clock(text: str) -> str:
    """The CSV text with the wall-clock columns removed, every other byte kept."""
    rows = list(csv.reader(io.StringIO(text)))
    if not rows:
        return text
    keep = [i for i, name in enumerate(rows[0]) if name not in WALL_CLOCK_COLUMNS]
    out = io.StringIO()
    w = csv.writer(out, lineterminator="\n")
    for r in rows:
        w.writerow([r[i] for i in keep])
    return out.getvalue()


def _fly_csv(session, cfg: dict, pose: str, seed: int) -> str:
    opts = FlightOptions(monitor=session.monitor)
    res = fly(session.backend, session.controller, session.goal, cfg["flight"], pose, seed, opts)
    assert res.status == "hard", res.status
    return pd.DataFrame(res.rows).to_csv(index=False, float_format="%.6g")


@pytest.mark.slow
def test_twin_flight_is_reproducible() -> None:
    with initialize_config_dir(config_dir=str(CONF), version_base="1.3"):
        raw = compose(config_name="fly", overrides=TINY)
    cfg = OmegaConf.to_container(raw, resolve=True)
    cfg.pop("hydra", None)
    runs = []
    for _ in range(2):  # a fresh session each time, and twice in one session
        s = build_session(cfg)
        try:
            runs.append(_fly_csv(s, cfg, "left", seed=5))
            if len(runs) == 1:
                runs.append(_fly_csv(s, cfg, "left", seed=5))
        finally:
            s.backend.close()
    clean = {without_wall_clock(r) for r in runs}
    assert len(runs) == 3 and len(clean) == 1
    assert len(runs[0].splitlines()) > 50  # a real flight, not an empty log


def _files(root: Path, pattern: str) -> dict[str, bytes]:
    return {str(p.relative_to(root)): p.read_bytes() for p in sorted(root.glob(pattern))}


def test_evaluation_is_reproducible_with_one_and_two_workers(tmp_path: Path) -> None:
    common = [*TINY, "eval.runs_per_pose=1", "eval.poses=[left,down_right]", "eval.progress=false"]
    dirs = []
    for w in (1, 2):
        out = tmp_path / f"w{w}"
        res = run_job("evaluate", *common, f"eval.workers={w}", f"hydra.run.dir={out}")
        assert res.returncode == 0, res.stderr[-3000:]
        dirs.append(out)
    a, b = dirs
    for name in ("metrics.json", "table.md", "goal.json"):
        assert (a / name).read_bytes() == (b / name).read_bytes(), name
    assert "| **Mean** | paper: teacher (sim) |" in (a / "table.md").read_text()  # beside ours
    assert _files(a, "flights/*.json") == _files(b, "flights/*.json")
    csv_a, csv_b = _files(a, "flights/*.csv"), _files(b, "flights/*.csv")
    assert len(csv_a) == 2 and csv_a.keys() == csv_b.keys()
    for k in csv_a:
        assert without_wall_clock(csv_a[k].decode()) == without_wall_clock(csv_b[k].decode()), k
    # a resumed evaluation (every flight done) rewrites the same metrics.json
    before = (a / "metrics.json").read_bytes()
    res = run_job("evaluate", *common, "eval.workers=2", f"hydra.run.dir={a}")
    assert res.returncode == 0, res.stderr[-3000:]
    assert (a / "metrics.json").read_bytes() == before


def test_teacher_data_is_reproducible_with_one_and_two_workers(tmp_path: Path) -> None:
    common = [
        "controller=teacher",
        "preset=quick",
        *TINY,
        "generate.teacher.runs_per_pose=1",
        "generate.teacher.val_runs_per_pose=0",
        "generate.teacher.poses=[left,down_right]",
        "generate.progress=false",
    ]
    dirs = []
    for w in (1, 2):
        out = tmp_path / f"w{w}"
        res = run_job("generate", *common, f"generate.workers={w}", f"hydra.run.dir={out}")
        assert res.returncode == 0, res.stderr[-3000:]
        dirs.append(out)
    a, b = dirs
    for pattern in ("runs/*/meta.json", "runs/*/images/*"):
        fa, fb = _files(a, pattern), _files(b, pattern)
        assert fa and fa == fb, pattern
    fa, fb = _files(a, "runs/*/frames.csv"), _files(b, "runs/*/frames.csv")
    assert len(fa) == 2 and fa.keys() == fb.keys()
    for k in fa:
        assert without_wall_clock(fa[k].decode()) == without_wall_clock(fb[k].decode()), k


def test_fly_job_writes_the_same_flight_csv_twice(tmp_path: Path) -> None:
    logs = []
    for i in range(2):
        out = tmp_path / f"f{i}"
        res = run_job("fly", *TINY, "fly.pose=down_right", "fly.seed=3", f"hydra.run.dir={out}")
        assert res.returncode == 0, res.stderr[-3000:]
        logs.append(without_wall_clock((out / "flight.csv").read_text()))
    assert logs[0] == logs[1] and len(logs[0].splitlines()) > 50
