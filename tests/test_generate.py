"""``python -m nser.generate``: runs whose frames, masks, part maps and labels agree; resume;
clear errors for bad input."""

from __future__ import annotations

import json
import shutil
from pathlib import Path

import cv2
import numpy as np
import pytest
import yaml
from conftest import run_job

SMALL = [
    "preset=quick",
    "camera.width=160",
    "camera.height=90",
    "generate.train_runs=3",
    "generate.val_runs=1",
    "generate.frames_per_run=6",
    "generate.progress=false",
]


@pytest.fixture(scope="module")
def dataset(tmp_path_factory) -> Path:
    out = tmp_path_factory.mktemp("gen") / "ds"
    res = run_job("generate", *SMALL, f"hydra.run.dir={out}")
    assert res.returncode == 0, res.stderr[-2000:]
    return out


@pytest.mark.slow
def test_runs_agree_with_their_ground_truth(dataset):
    summary = json.loads((dataset / "summary.json").read_text())
    assert summary["status"] == "ok" and summary["runs"] == 4 and summary["frames_total"] == 24
    runs = sorted((dataset / "runs").iterdir())
    assert [r.name for r in runs] == ["train_0000", "train_0001", "train_0002", "val_0000"]
    labelled = 0
    for run in runs:
        meta = json.loads((run / "meta.json").read_text())
        assert meta["complete"] and meta["n_frames"] == 6
        assert meta["intrinsics"]["f"] == pytest.approx(465.603 / 4, abs=0.01)
        table = (run / "frames.csv").read_text().splitlines()
        assert len(table) == 7 and table[0].startswith("frame,t,drone_x")
        for i in range(6):
            img = cv2.imread(str(run / "images" / f"{i:06d}.jpg"))
            mask = cv2.imread(str(run / "masks" / f"{i:06d}.png"), cv2.IMREAD_UNCHANGED)
            part = cv2.imread(str(run / "parts" / f"{i:06d}.png"), cv2.IMREAD_UNCHANGED)
            assert img.shape == (90, 160, 3) and mask.shape == part.shape == (90, 160)
            assert set(np.unique(part)) <= {0, 1, 2} and set(np.unique(mask)) <= {0, 255}
            assert np.array_equal(mask > 0, part > 0)  # front + back = mask, exactly
            label = (run / "labels" / f"{i:06d}.txt").read_text().split()
            if label:
                labelled += 1
                xy = (np.array(label[1:], float).reshape(-1, 2) * [160, 90]).astype(np.int32)
                poly = np.zeros_like(mask)
                cv2.fillPoly(poly, [xy], 1)
                inter = ((poly > 0) & (mask > 0)).sum()
                assert inter / max((poly > 0).sum(), 1) > 0.6  # the polygon covers the car
    assert labelled > 10
    ds = yaml.safe_load((dataset / "dataset.yaml").read_text())
    assert ds["names"] == {0: "car"} and len(ds["train"]) == 3 and len(ds["val"]) == 1
    assert all(Path(p).is_dir() for p in ds["train"] + ds["val"])
    val_meta = json.loads((dataset / "runs" / "val_0000" / "meta.json").read_text())
    assert val_meta["gimbal_deg"] == 45.0


def test_rerun_resumes_and_skips_complete_runs(dataset, tmp_path):
    copy = tmp_path / "ds"
    shutil.copytree(dataset, copy)
    shutil.rmtree(copy / "runs" / "train_0001")
    res = run_job("generate", *SMALL, f"hydra.run.dir={copy}")
    assert res.returncode == 0, res.stderr[-2000:]
    s = json.loads((copy / "summary.json").read_text())
    assert s["skipped"] == 3 and s["generated"] == 1
    # deterministic: the regenerated run equals the original one
    a = (dataset / "runs" / "train_0001" / "frames.csv").read_text()
    assert a == (copy / "runs" / "train_0001" / "frames.csv").read_text()


def test_damaged_run_folder_is_regenerated_and_said_in_the_log(dataset, tmp_path):
    copy = tmp_path / "ds"
    shutil.copytree(dataset, copy)
    (copy / "runs" / "train_0000" / "images" / "000003.jpg").unlink()
    res = run_job("generate", *SMALL, f"hydra.run.dir={copy}")
    assert res.returncode == 0, res.stderr[-2000:]
    log = res.stdout + res.stderr
    assert "train_0000" in log and "damaged" in log and "Traceback" not in log
    s = json.loads((copy / "summary.json").read_text())
    assert s["generated"] == 1 and s["skipped"] == 3
    assert (copy / "runs" / "train_0000" / "images" / "000003.jpg").is_file()


def test_changed_configuration_is_not_mixed_into_old_runs(dataset, tmp_path):
    copy = tmp_path / "ds"
    shutil.copytree(dataset, copy)
    res = run_job("generate", *SMALL, "generate.frames_per_run=7", f"hydra.run.dir={copy}")
    assert res.returncode == 2 and "another configuration" in res.stderr


@pytest.mark.parametrize(
    ("override", "needle"),
    [
        ("generate.gimbals=[20,45]", "generate.gimbals"),
        ("generate.qualities=[ultra]", "generate.qualities"),
        ("generate.image_format=bmp", "generate.image_format"),
        ("sim.carpet.style=plaid", "sim.carpet.style"),
    ],
)
def test_bad_values_get_one_paragraph(tmp_path, override, needle):
    res = run_job("generate", *SMALL, override, f"hydra.run.dir={tmp_path / 'x'}")
    assert res.returncode == 2, res.stdout + res.stderr
    assert needle in res.stderr and "Traceback" not in res.stderr
    assert not (tmp_path / "x" / "runs").exists() or not any((tmp_path / "x" / "runs").iterdir())


def test_unwritable_output_folder(tmp_path):
    blocker = tmp_path / "file"
    blocker.write_text("not a folder")
    res = run_job("generate", *SMALL, f"hydra.run.dir={blocker}/sub")
    assert res.returncode == 2
    assert f"{blocker}/sub" in res.stderr and "hydra.run.dir" in res.stderr
    assert "Traceback" not in res.stderr


def test_bad_override_key_is_reported_by_hydra(tmp_path):
    res = run_job("generate", "generate.no_such_key=1", f"hydra.run.dir={tmp_path}")
    assert res.returncode != 0 and "no_such_key" in res.stderr


def test_twin_cache_is_bounded_and_closes_what_it_drops(monkeypatch):
    """A randomised scene is a new twin per run: the worker keeps the last few, closing the
    others, instead of a pybullet world per run."""
    import nser.generate as gen

    made: list = []

    class FakeTwin:
        def __init__(self, sim, camera, quality=None):
            self.carpet, self.closed = sim.get("carpet"), False
            made.append(self)

        def close(self):
            self.closed = True

    monkeypatch.setattr(gen, "Twin", FakeTwin)
    monkeypatch.setattr(gen, "_TWINS", type(gen._TWINS)())
    for i in range(gen.MAX_TWINS + 3):
        gen._twin({"name": "t"}, {}, "low", ("blobs", i), 0)
    assert len(gen._TWINS) == gen.MAX_TWINS
    assert [t.closed for t in made] == [True] * 3 + [False] * gen.MAX_TWINS
    again = gen._twin({"name": "t"}, {}, "low", ("blobs", 3), 0)  # still kept: no new twin
    assert again is made[3] and len(made) == gen.MAX_TWINS + 3
    gen._twin({"name": "t"}, {}, "low", ("blobs", 99), 0)  # drops the least recently used: 4
    assert made[4].closed and not made[3].closed


def test_runs_of_a_randomised_dataset_get_their_own_scenes():
    """A run's carpet seed also seeds its whole randomised scene: 2000 runs draw 2000 of them
    (a range of 1000 seeds gave 735 runs about 520 scenes, a third of them shared)."""
    from nser.app.stages import resolved_config
    from nser.generate import run_carpet, run_specs

    g = resolved_config("generate", ["generate.train_runs=1900", "generate.val_runs=100"])
    specs = run_specs(g["generate"], g["sim"])
    carpets = [run_carpet(np.random.default_rng(s["seed"])) for s in specs]
    assert len({seed for _, seed in carpets}) == len(specs) == 2000
    assert carpets == [run_carpet(np.random.default_rng(s["seed"])) for s in specs]  # reproducible
