"""The second renderer (Blender Cycles): its camera and part-map geometry, its held-out views,
and (where Blender's ``bpy`` is found: this interpreter, ``$NSER_BLENDER_PYTHON`` or ``blender``)
tiny renders whose own ground truth agrees with the twin's and a complete held-out run folder."""

from __future__ import annotations

import json
import math
from pathlib import Path

import numpy as np
import pytest
from conftest import CONF, load_conf
from omegaconf import OmegaConf

from nser.core.errors import ConfigError
from nser.geometry.camera import Intrinsics, camera_rotation
from nser.geometry.obb import PART_BACK, PART_FRONT
from nser.render.blender import has_bpy, worker_command
from nser.render.geometry import blender_camera, envelope_views, part_map, project_points

BPY = has_bpy()
needs_bpy = pytest.mark.skipif(
    not BPY, reason="Blender's bpy not found (set NSER_BLENDER_PYTHON to a Python with bpy)"
)


def test_blender_camera_looks_along_the_optical_axis():
    intr = Intrinsics(64, 36, 50.0, 35.0, 15.0)
    R = camera_rotation(0.3, math.radians(45))  # noqa: N806
    cam = blender_camera(intr, np.array([1.0, 2.0, 3.0]), R)
    m = np.asarray(cam["matrix"])
    # Blender cameras look down their local -z with +y up: those are OpenCV's +z and -y
    np.testing.assert_allclose(-m[:3, 2], R[:, 2], atol=1e-12)
    np.testing.assert_allclose(m[:3, 1], -R[:, 1], atol=1e-12)
    np.testing.assert_allclose(m[:3, 3], [1.0, 2.0, 3.0])
    assert cam["hfov_rad"] == pytest.approx(2 * math.atan(32 / 50.0))
    # principal point 3 px right of centre → the image content moves left: negative x shift
    assert cam["shift"] == pytest.approx([-3 / 64, -3 / 64])


def test_part_map_splits_at_the_car_centre():
    intr = Intrinsics.from_hfov(64, 36, 60.0)
    R = camera_rotation(0.0, math.radians(90))  # noqa: N806 - straight down, image up = +x
    pos = np.array([0.05, 0.0, 1.0])
    depth = np.full((36, 64), 1.0, np.float32)
    mask = np.ones((36, 64), bool)
    part = part_map(mask, depth, intr, pos, R)
    assert set(np.unique(part)) == {PART_FRONT, PART_BACK}
    # the pixel row of world x = 0 separates front (x >= 0, above it) from back
    row = project_points(np.array([[0.0, 0.0, 0.0]]), intr, pos, R)[0, 1]
    v = np.arange(36) + 0.5
    assert (part[v < row - 0.5] == PART_FRONT).all() and (part[v > row + 0.5] == PART_BACK).all()
    # turning the car by 180° swaps front and back
    flipped = part_map(mask, depth, intr, pos, R, car_yaw=math.pi)
    assert ((flipped == PART_FRONT) == (part == PART_BACK)).mean() > 0.95
    assert not part_map(np.zeros_like(mask), depth, intr, pos, R).any()


def test_envelope_views_face_the_car_at_flight_altitude():
    sim = load_conf("sim", "twin")
    starts = [(p["x"], p["y"], math.radians(p["yaw_deg"])) for p in sim["poses"].values()]
    goal = (sim["goal"]["x"], sim["goal"]["y"], math.radians(sim["goal"]["yaw_deg"]))
    views = envelope_views(np.random.default_rng(0), 25, 5, starts, goal, 1.1, 0.05)
    assert len(views) == 25
    for x, y, z, yaw in views:
        bearing = math.atan2(-y, -x)  # from the drone to the car
        off = math.degrees(abs(math.atan2(math.sin(yaw - bearing), math.cos(yaw - bearing))))
        assert off < 60 and 0.3 < math.hypot(x, y) < 2.4 and abs(z - 1.1) < 0.3
    again = envelope_views(np.random.default_rng(0), 25, 5, starts, goal, 1.1, 0.05)
    assert views == again


def test_a_missing_blender_interpreter_is_a_clear_error(tmp_path):
    with pytest.raises(ConfigError, match=r"render_heldout.python=.*pip install bpy"):
        worker_command(str(tmp_path / "no-python"))


def _job_cfg(tmp_path: Path, **over):
    r = OmegaConf.load(CONF / "render_heldout.yaml")["render_heldout"]
    cam = load_conf("camera", "anafi")
    cam.update(width=64, height=36, hfov_deg=25.0)
    cfg = OmegaConf.create(
        {
            "sim": load_conf("sim", "twin"),
            "camera": cam,
            "drone": load_conf("drone", "anafi"),
            "render_heldout": OmegaConf.to_container(r),
        }
    )
    small = {"frames": 3, "paths": 3, "samples": 2, "denoise": False, "quality": "low"}
    cfg.render_heldout.update({**small, "threads": 2, **over})
    return cfg


@pytest.mark.parametrize(
    ("key", "value", "needle"),
    [
        ("frames", 0, "render_heldout.frames"),
        ("gimbal_deg", 10, "render_heldout.gimbal_deg"),
        ("carpet", "plaid", "render_heldout.carpet"),
    ],
)
def test_bad_values_are_config_errors(tmp_path, key, value, needle):
    from nser.render_heldout import run

    with pytest.raises(ConfigError, match=needle):
        run(_job_cfg(tmp_path, **{key: value}), tmp_path)
    assert not (tmp_path / "runs").exists()


@needs_bpy
@pytest.mark.parametrize("labels", ["annotation", "body"])
def test_heldout_run_carries_the_part_labels_sim_names(tmp_path, labels):
    """Blender's body part maps are written in the meaning ``sim.part_labels`` names, as the
    twin's: annotation labels split each frame's car mask by the paper's rule."""
    import cv2

    from nser.data.runs import read_table
    from nser.geometry.split import heading_split
    from nser.render_heldout import run

    cfg = _job_cfg(tmp_path)
    cfg.sim.part_labels = labels
    run_dir = Path(run(cfg, tmp_path)["run_dir"])
    table = read_table(run_dir)
    intr = Intrinsics.from_dict(json.loads((run_dir / "meta.json").read_text())["intrinsics"])
    straight = 0
    for _, row in table.iterrows():
        part = cv2.imread(
            str(run_dir / "parts" / f"{int(row['frame']):06d}.png"), cv2.IMREAD_UNCHANGED
        )
        split = heading_split(
            part > 0, intr, row["drone_yaw"], math.radians(row["gimbal_deg"]), row["car_yaw"]
        )
        straight += np.array_equal(part, split)
    if labels == "annotation":
        assert straight == len(table)
    else:  # the body labels' boundary follows the car's height, not a line across the centroid
        assert straight < len(table)


@needs_bpy
def test_blender_ground_truth_agrees_with_the_twin(sim_cfg, camera_cfg, tmp_path):
    from nser.render.blender import Camera, render, scene_description
    from nser.sim.twin import Twin

    cam = dict(camera_cfg, width=64, height=36, hfov_deg=25.0)
    twin = Twin(dict(sim_cfg, part_labels="body"), cam, quality="low")  # Blender's own labels
    try:
        twin.set_gimbal(45.0)
        poses = [(-0.8, 0.0, 0.8, 0.0), (0.0, 0.8, 0.8, -math.pi / 2)]
        cams = [Camera(f"c{i}", twin.intr, *twin.camera_pose(*p)) for i, p in enumerate(poses)]
        scene = scene_description(twin, {}, tmp_path)
        settings = {"samples": 2, "denoise": False, "threads": 2}
        frames = list(render(scene, cams, settings, tmp_path, twin.scene.car_yaw))
        for p, fr in zip(poses, frames, strict=True):
            ref = twin.render(*p)
            assert fr.rgb.shape == (36, 64, 3) and fr.rgb.std() > 5  # a real image, not a blank
            centre = project_points(np.array([[0, 0, 0.04]]), twin.intr, fr.cam_pos, fr.R_wc)[0]
            assert fr.mask[int(centre[1]), int(centre[0])]
            iou = (fr.mask & ref.mask).sum() / (fr.mask | ref.mask).sum()
            assert iou > 0.7, iou
            both = fr.mask & ref.mask
            assert (fr.part[both] == ref.part[both]).mean() > 0.9
            assert (fr.part == PART_FRONT).sum() > 10 and (fr.part == PART_BACK).sum() > 10
            assert np.median(np.abs(fr.depth[both] - ref.depth[both])) < 0.01  # planar depth, m
        # an off-centre principal point (a calibrated camera) shifts the image the same way
        off = Intrinsics(64, 36, twin.intr.f, twin.intr.cx + 8, twin.intr.cy - 4)
        shifted = Camera("shifted", off, cams[0].cam_pos, cams[0].R_wc)
        fr = next(render(scene, [shifted], settings, tmp_path / "s", twin.scene.car_yaw))
        v, u = np.nonzero(frames[0].mask)
        v2, u2 = np.nonzero(fr.mask)
        assert u2.mean() - u.mean() == pytest.approx(8, abs=1.0)
        assert v2.mean() - v.mean() == pytest.approx(-4, abs=1.0)
    finally:
        twin.close()


@needs_bpy
def test_job_writes_a_complete_heldout_run_and_resumes(tmp_path):
    from nser.data.runs import check_run, read_table
    from nser.render_heldout import run

    cfg = _job_cfg(tmp_path)
    res = run(cfg, tmp_path)
    meta = check_run(Path(res["run_dir"]))
    assert meta["source"] == "blender" and meta["renderer"]["engine"] == "blender-cycles"
    assert meta["n_frames"] == 3 and meta["intrinsics"]["width"] == 64
    table = read_table(Path(res["run_dir"]))
    assert (table["car_pixels"] > 0).all() and (table["front_pixels"] > 0).all()
    # the twin at the same poses sees the same car (a look change, not a scene change)
    agree = json.loads((tmp_path / "twin_agreement.json").read_text())
    assert agree["frames"] == 3 and agree["mask_iou"]["mean"] > 0.6, agree["mask_iou"]
    assert (tmp_path / "twin_vs_blender.png").is_file()
    again = run(cfg, tmp_path)
    assert again["rendered"] == 0 and again["frames"] == 3


def test_frames_of_another_configuration_are_not_reused(tmp_path):
    from nser.render_heldout import _claim

    frames = tmp_path / "frames"
    frames.mkdir()
    (frames / "000000.png").write_bytes(b"x")
    _claim(tmp_path, "aaa")  # no stamp: unknown origin, rendered afresh
    assert not frames.exists()
    frames.mkdir()
    (frames / "000000.png").write_bytes(b"x")
    _claim(tmp_path, "aaa")  # same configuration: an interrupted render resumes
    assert (frames / "000000.png").is_file()
    _claim(tmp_path, "bbb")
    assert not frames.exists() and (tmp_path / "spec_hash.txt").read_text().strip() == "bbb"


def test_pipeline_leaves_the_heldout_stages_out_without_bpy(monkeypatch):
    import nser.render.blender as blender
    from nser.app import stages

    names = stages.closure(["eval_heldout"])
    assert names[-2:] == ["render_heldout", "eval_heldout"] and "train_yolo" in names
    monkeypatch.setattr(blender, "has_bpy", lambda python=None: False)
    out = stages.unavailable(names)
    assert set(out) == {"render_heldout", "eval_heldout"}
    assert "bpy" in out["render_heldout"] and out["eval_heldout"] == "needs render_heldout"
    monkeypatch.setattr(blender, "has_bpy", lambda python=None: True)
    assert stages.unavailable(names) == {}


@pytest.mark.slow
def test_heldout_stages_compose_with_the_pipeline_preset():
    from nser.app import stages

    fake = {
        "render_heldout": {"run_dir": "/x/runs/heldout_blender"},
        "train_yolo": {"weights": "/y/best.pt", "imgsz": 160},
        "train_splitter": {"best_checkpoint": "/z/best.ckpt"},
    }
    args = stages.BY_NAME["eval_heldout"].args(fake)
    cfg = stages.resolved_config("perceval", ["preset=quick", *args])
    assert cfg is not None and cfg["perceval"]["source"] == "/x/runs/heldout_blender"
    assert cfg["perception"]["imgsz"] == 160 and cfg["perception"]["yolo_weights"] == "/y/best.pt"
    rh = stages.resolved_config("render_heldout", ["preset=quick"])
    assert rh is not None and rh["render_heldout"]["frames"] == 12


def test_report_shows_the_heldout_perception(tmp_path):
    import cv2

    from nser.report.document import build_markdown

    sheet = tmp_path / "ev" / "worst_frames.png"
    sheet.parent.mkdir()
    cv2.imwrite(str(sheet), np.zeros((8, 8, 3), np.uint8))
    outputs = {
        "render_heldout": {"run_dir": "/x/runs/heldout_blender", "twin_mask_iou": 0.934},
        "eval_heldout": {
            "dir": str(sheet.parent),
            "frames": 60,
            "detection_rate": 0.95,
            "box_iou": 0.81,
            "mask_iou": 0.83,
            "keypoint_error_px_median": 4.2,
            "keypoint_within_rate": 0.9,
            "keypoint_threshold_px_at_640": 10.0,
            "worst_frames_png": str(sheet),
        },
    }
    meta = {
        "name": "t",
        "machine": {},
        "device": "no GPU",
        "preset": "quick",
        "finished": "now",
        "total_min": 0.0,
        "run_min": 0.0,
    }
    text, images = build_markdown(outputs, [], meta, "", tmp_path)
    assert "## Held-out frames of a second renderer (Blender Cycles)" in text
    assert "| 0.950 | 0.810 | 0.830 | 4.2 | 0.900 |" in text and "0.934" in text
    assert "ev/worst_frames.png" in text and sheet in images


def test_every_stage_has_a_pipeline_overrides_entry():
    """``pipeline.overrides`` is a struct: a stage missing there cannot be given overrides."""
    from nser.app import stages

    overrides = OmegaConf.load(CONF / "pipeline.yaml")["pipeline"]["overrides"]
    assert set(stages.STAGE_NAMES) <= set(overrides)
