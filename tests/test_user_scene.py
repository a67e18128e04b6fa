"""The user's own scene in the twin: a target mesh, floor/wall photos and a calibrated camera."""

from __future__ import annotations

import copy
import math

import cv2
import numpy as np
import pytest

from nser.core.errors import ConfigError
from nser.geometry.calibration import Calibration, render_maps
from nser.geometry.camera import Intrinsics, world_to_camera
from nser.geometry.obb import PART_BACK, PART_FRONT
from nser.sim.assets import align_rotation, axis_vector, car_transform, toy_car
from nser.sim.poses import Pose2D

trimesh = pytest.importorskip("trimesh")

SMALL = {"width": 192, "height": 108}


def _twin(sim_cfg, camera_cfg, tmp_path, quality="low", camera=None, **groups):
    from nser.sim.twin import Twin

    sim = copy.deepcopy(sim_cfg)
    for key, value in groups.items():
        sim[key] = {**sim.get(key, {}), **value}
    sim.setdefault("target", {})["cache_dir"] = str(tmp_path / "cache")
    return Twin(sim, {**camera_cfg, **SMALL, **(camera or {})}, quality=quality)


def _front_back_ok(tw, fr) -> bool:
    """The front part's centroid is nearer the projected front point than the back's is."""
    car = tw.scene.car
    pts = np.array([[car.half_length, 0, car.height / 2], [-car.half_length, 0, car.height / 2]])
    uv = fr.intr.distort(fr.intr.project(world_to_camera(pts, fr.cam_pos, fr.R_wc)))
    cen = [np.array(np.nonzero(fr.part == p)[::-1]).mean(1) + 0.5 for p in (PART_FRONT, PART_BACK)]
    return bool(
        np.linalg.norm(cen[0] - uv[0]) < np.linalg.norm(cen[0] - uv[1])
        and np.linalg.norm(cen[1] - uv[1]) < np.linalg.norm(cen[1] - uv[0])
    )


# -- pure geometry -------------------------------------------------------------------------------
def test_axes_and_alignment():
    assert np.array_equal(axis_vector("k", "y"), [0, 1, 0])
    with pytest.raises(ConfigError, match="not an axis"):
        axis_vector("sim.target.front_axis", "forward")
    R = align_rotation(axis_vector("f", "-y"), axis_vector("u", "+x"))  # noqa: N806
    assert np.allclose(R @ [0, -1, 0], [1, 0, 0]) and np.allclose(R @ [1, 0, 0], [0, 0, 1])
    assert np.linalg.det(R) == pytest.approx(1.0)
    with pytest.raises(ConfigError, match="perpendicular"):
        align_rotation(axis_vector("f", "+z"), axis_vector("u", "-z"))
    T = car_transform(
        np.array([[0, -2, 0], [1, 2, 4]]), np.array([0, 1.0, 0]), np.array([0, 0, 1.0]), 0.5
    )  # noqa: N806
    corners = np.array([[0, -2, 0, 1], [1, 2, 4, 1]]) @ T.T
    assert abs(corners[1, 0] - corners[0, 0]) == pytest.approx(0.5)  # length along the front
    assert min(corners[:, 2]) == pytest.approx(0.0)


def _write_multi_material_obj(scene, path):
    """OBJ + MTL with one ``usemtl`` (a Kd colour) per part of the scene."""
    lines, mtl, base = [f"mtllib {path.stem}.mtl"], [], 1
    for i, g in enumerate(scene.dump(concatenate=False)):
        textured = isinstance(g.visual, trimesh.visual.TextureVisuals)
        rgb = np.ones(3) * 0.9 if textured else np.asarray(g.visual.face_colors[0][:3]) / 255
        mtl += [f"newmtl m{i}", "Kd {:.3f} {:.3f} {:.3f}".format(*rgb)]
        lines += [f"usemtl m{i}"] + ["v {:.6f} {:.6f} {:.6f}".format(*v) for v in g.vertices]
        lines += ["f {} {} {}".format(*(f + base)) for f in g.faces]
        base += len(g.vertices)
    path.write_text("\n".join(lines) + "\n")
    path.with_suffix(".mtl").write_text("\n".join(mtl) + "\n")


# -- target meshes -------------------------------------------------------------------------------
@pytest.mark.parametrize(
    ("fmt", "front", "up"),
    [("obj", "+x", "+z"), ("glb", "-y", "+z"), ("stl", "+z", "+y"), ("ply", "-x", "+z")],
)
def test_target_mesh_formats_axes_and_parts(sim_cfg, camera_cfg, tmp_path, fmt, front, up):
    mesh = toy_car(0.4, front, up)
    path = tmp_path / f"car.{fmt}"
    if fmt == "obj":  # several materials with Kd colours, the way modelling tools write them
        _write_multi_material_obj(mesh, path)
    elif fmt in ("stl", "ply"):
        parts = mesh.dump(concatenate=False)
        for g in parts:  # PLY stores per-face colours, no textures
            if isinstance(g.visual, trimesh.visual.TextureVisuals):
                g.visual = g.visual.to_color()
        mesh = trimesh.util.concatenate(parts)
        mesh.visual = trimesh.visual.ColorVisuals(mesh) if fmt == "stl" else mesh.visual
    if fmt != "obj":
        mesh.export(path)
    target = {
        "mesh": str(path),
        "length_m": 0.45,
        "front_axis": front,
        "up_axis": up,
        "color": [0.1, 0.8, 0.1],
    }
    with _twin(sim_cfg, camera_cfg, tmp_path, target=target) as tw:
        car = tw.scene.car
        assert 2 * car.half_length == pytest.approx(0.45, rel=0.06)  # scaled from its front axis
        assert car.half_width < car.half_length and car.height < car.half_length  # turned upright
        side = tw.render(0.0, 1.0, 1.1, -math.pi / 2)
        assert _front_back_ok(tw, side)
        g = Pose2D.from_cfg(sim_cfg["goal"])
        fr = tw.render(g.x, g.y, 1.1, g.yaw)
        rgb = fr.rgb[fr.mask].astype(float).mean(0)
        if fmt == "stl":  # no colours in the file: the configured colour
            assert rgb[1] > rgb[0] + 30 and rgb[1] > rgb[2] + 30
        else:  # the model's own red body
            assert rgb[0] > rgb[1] + 30
        assert (tmp_path / "cache").is_dir()


def test_textures_of_a_mesh_are_rendered(sim_cfg, camera_cfg, tmp_path):
    path = tmp_path / "car.glb"
    toy_car().export(path)
    with _twin(sim_cfg, camera_cfg, tmp_path, target={"mesh": str(path), "length_m": 0.45}) as tw:
        tw.set_gimbal(90.0)
        fr = tw.render(0.0, 0.0, 1.1, 0.0, rgb=True)  # straight above: the textured roof
        roof = fr.rgb[fr.mask]
        yellow = (roof[:, 0] > 150) & (roof[:, 1] > 150) & (roof[:, 2] < 110)
        dark = roof.max(1) < 90
        assert yellow.sum() > 20 and dark.sum() > 20


def _bad_mesh(tmp_path, kind):
    p = tmp_path / f"bad_{kind}.obj"
    if kind == "garbage":
        p.write_bytes(b"\x00\x01not a mesh at all\xff" * 20)
    elif kind == "zero":
        p.write_text("v 0 0 0\nv 0 0 0\nv 0 0 0\nf 1 2 3\n")
    elif kind == "flat":
        p.write_text("v 0 0 0\nv 0 1 0\nv 0 0 1\nf 1 2 3\n")  # no extent along +x
    return p


@pytest.mark.parametrize(
    ("target", "match"),
    [
        ({"mesh": "nope/car.glb", "length_m": 0.4}, "does not exist"),
        ({"mesh": "garbage", "length_m": 0.4}, "no triangles|could not be loaded"),
        ({"mesh": "zero", "length_m": 0.4}, "no triangles|zero extent"),
        ({"mesh": "flat", "length_m": 0.4}, "zero extent"),
        ({"mesh": "car", "length_m": None}, "length_m"),
        ({"mesh": "car", "length_m": 0.4, "front_axis": "front"}, "not an axis"),
        ({"mesh": "car", "length_m": 0.4, "up_axis": "+x"}, "perpendicular"),
        ({"mesh": "car.fbx", "length_m": 0.4}, "assimp export"),
        ({"mesh": "car", "length_m": 0.4, "color": [2, 0, 0]}, "color"),
    ],
)
def test_bad_target_is_a_config_error_and_writes_nothing(
    sim_cfg, camera_cfg, tmp_path, target, match
):
    from nser.sim.twin import check_scene

    car = tmp_path / "car.glb"
    toy_car().export(car)
    (tmp_path / "car.fbx").write_bytes(b"Kaydara FBX Binary")
    names = {"car": car, "car.fbx": tmp_path / "car.fbx"}
    mesh = target["mesh"]
    target = dict(
        target,
        mesh=str(
            names.get(mesh)
            or (_bad_mesh(tmp_path, mesh) if mesh in ("garbage", "zero", "flat") else mesh)
        ),
    )
    sim = dict(sim_cfg, target={**target, "cache_dir": str(tmp_path / "cache")})
    with pytest.raises(ConfigError, match=match):
        check_scene(sim, {**camera_cfg, **SMALL})
    assert not (tmp_path / "cache").exists()


# -- floor and walls -----------------------------------------------------------------------------
def test_floor_and_wall_photos(sim_cfg, camera_cfg, tmp_path):
    green = np.zeros((40, 80, 3), np.uint8)
    green[:, :, 1] = 200
    green[:, :40, 0] = 200  # left half yellow: the tiling shows
    cv2.imwrite(str(tmp_path / "floor.png"), cv2.cvtColor(green, cv2.COLOR_RGB2BGR))
    blue = np.full((20, 20, 3), (30, 30, 220), np.uint8)
    cv2.imwrite(str(tmp_path / "wall.png"), cv2.cvtColor(blue, cv2.COLOR_RGB2BGR))
    floor = {
        "image": [str(tmp_path / "wall.png"), str(tmp_path / "floor.png")],
        "tile_m": 0.5,
        "pick": 1,
    }
    walls = {"image": str(tmp_path / "wall.png"), "tile_m": 1.0}
    with _twin(sim_cfg, camera_cfg, tmp_path, floor=floor, walls=walls) as tw:
        carpet = tw.textures[0]
        ppm = float(tw.q["texture_ppm"])
        assert carpet.shape[:2] == (round(4.0 * ppm), round(5.0 * ppm))
        period = round(0.5 * ppm)
        assert np.array_equal(carpet[:, :period], carpet[:, period : 2 * period])  # tiled
        g = Pose2D.from_cfg(sim_cfg["goal"])
        fr = tw.render(g.x, g.y, 1.1, g.yaw)
        bottom = fr.rgb[-10:].reshape(-1, 3).astype(float).mean(0)
        assert bottom[1] > 90 and bottom[2] < 40  # the green/yellow photo, shaded
        tw.set_gimbal(30.0)
        fr = tw.render(g.x, g.y, 1.1, math.pi)  # toward the far wall
        top = fr.rgb[:5].reshape(-1, 3).astype(float).mean(0)
        assert top[2] > top[0] + 60  # the blue wall image


def test_missing_floor_image_is_a_config_error(sim_cfg, camera_cfg, tmp_path):
    from nser.sim.twin import check_scene

    with pytest.raises(ConfigError, match=r"sim.floor.image=.*does not exist"):
        check_scene(dict(sim_cfg, floor={"image": str(tmp_path / "no.jpg")}), camera_cfg)
    (tmp_path / "bad.png").write_text("not an image")
    with pytest.raises(ConfigError, match="sim.walls.image=.*not an image"):
        check_scene(dict(sim_cfg, walls={"image": str(tmp_path / "bad.png")}), camera_cfg)


# -- calibrated camera ---------------------------------------------------------------------------
def test_render_maps_grow_to_hold_barrel_rays():
    cal = Calibration(192, 108, 140.0, 139.0, 97.0, 53.0, (-0.3, 0.1, 0.0, 0.0, 0.0))
    render, mx, my = render_maps(cal)
    assert render.width > 192 and render.height > 108 and render.f == 140.0
    assert mx.shape == (108, 192) and mx.min() >= -0.5 and mx.max() <= render.width
    # the real image centre samples the render at the same ray
    assert mx[53, 97] + 0.5 - render.cx == pytest.approx(97.5 - 97.0, abs=0.05)


@pytest.mark.parametrize(
    "cal_text",
    [
        pytest.param(  # with lens distortion: a 1280×720 lens map (11 s), in the slow tier
            "# size: 1280 720\n930 0 650\n0 925 352\n0 0 1\n-0.28 0.09 0.0005 -0.0008 0\n",
            marks=pytest.mark.slow,
        ),
        "# size: 640 360\n470 0 300\n0 470 190\n0 0 1\n",  # off-centre principal point, no lens
    ],
)
def test_calibrated_twin_ground_truth_follows_the_lens(sim_cfg, camera_cfg, tmp_path, cal_text):
    (tmp_path / "cam.txt").write_text(cal_text)
    cam = {"calibration": str(tmp_path / "cam.txt")}
    with (
        _twin(sim_cfg, camera_cfg, tmp_path, camera=cam) as tw,
        _twin(sim_cfg, camera_cfg, tmp_path, "high", camera=cam) as hq,
    ):
        intr = tw.intr
        assert (intr.width, intr.height) == (192, 108)
        assert intr.lens is None or intr.lens.has_distortion
        for x, y, yaw in ((0.0, 1.0, -math.pi / 2), (1.0, -1.0, 2.356), (-1.12, 0.0, 0.0)):
            fr = tw.render(x, y, 1.1, yaw)
            centre = np.array([[0.0, 0.0, tw.scene.car.height / 2]])
            u, v = intr.distort(intr.project(world_to_camera(centre, fr.cam_pos, fr.R_wc)))[0]
            assert fr.mask[int(v), int(u)]
            assert _front_back_ok(tw, fr)
            # the frame and its labels agree: the blue racecar is where the mask is
            assert fr.rgb[fr.mask][:, 2].mean() > fr.rgb[~fr.mask][:, 2].mean() + 30
            hf = hq.render(x, y, 1.1, yaw)
            iou = (hf.mask & fr.mask).sum() / (hf.mask | fr.mask).sum()
            assert iou > 0.7  # supersampled ground truth agrees


class _Fixed:
    """A perception that sees fixed keypoints."""

    needs_rgb = False

    def __init__(self, kp):
        self.kp = kp

    def reset(self):
        pass

    def __call__(self, obs):
        from nser.perception.base import PerceptionResult

        return PerceptionResult(self.kp)


def test_teacher_undistorts_keypoints_and_goal():
    from conftest import load_conf

    from nser.flight.controllers import TeacherController
    from nser.perception.base import Observation

    cfg = load_conf("controller", "teacher")
    cal = Calibration(640, 360, 470.0, 455.0, 322.0, 178.0, (-0.25, 0.07, 0.0, 0.0, 0.0))
    lens, ideal = Intrinsics.from_calibration(cal), cal.intrinsics()
    goal_i = np.array([[300.0, 150.0], [345.0, 150.0], [345.0, 210.0], [300.0, 210.0]])
    now_i = goal_i + [[-40.0, 25.0]] * 4 + np.array([[0, 0], [10, 0], [10, 5], [0, 5.0]])
    goal_d, now_d = cal.distort(goal_i), cal.distort(now_i)  # what the camera's frames show
    a = TeacherController(_Fixed(now_d), lens, goal_d, cfg, 1.1, 45.0)
    b = TeacherController(_Fixed(now_i), ideal, goal_i, cfg, 1.1, 45.0)
    c = TeacherController(_Fixed(now_d), ideal, goal_d, cfg, 1.1, 45.0)  # lens ignored
    da, db, dc = (k(Observation(t=0.0)) for k in (a, b, c))
    assert np.allclose(a.law.goal, goal_i, atol=1e-3)
    assert np.allclose(da.v, db.v, atol=1e-6) and np.array_equal(da.pcmd, db.pcmd)
    assert not np.allclose(dc.v, db.v, atol=1e-3)  # the lens matters here


def test_intrinsics_undistort_is_identity_without_lens():
    i = Intrinsics.from_hfov(64, 36)
    pts = np.array([[1.0, 2.0], [30.0, 20.0]])
    assert i.undistort(pts) is pts and i.undistort(None) is None
    cal = Calibration(64, 36, 50.0, 50.0, 32.0, 18.0, (-0.2, 0.0, 0.0, 0.0, 0.0))
    j = Intrinsics.from_calibration(cal)
    assert j.lens is cal and j.to_dict()["lens"]["dist"][0] == -0.2
    assert "lens" not in i.to_dict()
    assert Intrinsics.from_dict(i.to_dict()) == i
    back = Intrinsics.from_dict(j.to_dict())
    assert back == j and back.lens == cal
    assert np.allclose(j.distort(j.undistort(pts)), pts, atol=1e-3)
    assert j.scaled(2).lens.width == 128


def test_example_files_make_a_user_scene(sim_cfg, camera_cfg, tmp_path):
    """The walkthrough's files (docs/user_scene.md): mesh + length + floor photo + calibration."""
    from nser.sim.examples import write_examples

    files = write_examples(tmp_path / "files")
    target = {"mesh": str(files["mesh"]), "length_m": 0.45, "front_axis": "-y"}
    floor = {"image": str(files["floor"]), "tile_m": 1.0}
    cam = {"calibration": str(files["calibration"])}
    with _twin(sim_cfg, camera_cfg, tmp_path, camera=cam, target=target, floor=floor) as tw:
        assert tw.intr.lens is not None and tw.intr.lens.fx == pytest.approx(925.0 * 192 / 1280)
        g = Pose2D.from_cfg(sim_cfg["goal"])
        fr = tw.render(g.x, g.y, 1.1, g.yaw)
        v, u = np.nonzero(fr.mask)
        assert abs(u.mean() - 96) < 8  # centred, seen from behind
        assert (fr.part[fr.mask] == PART_BACK).mean() > 0.5  # the back faces the goal camera


# -- randomisation -------------------------------------------------------------------------------
def _random_cfg(tmp_path, carpet_seed=0):
    from conftest import CONF
    from hydra import compose, initialize_config_dir
    from omegaconf import OmegaConf

    with initialize_config_dir(config_dir=str(CONF), version_base="1.3"):
        sim = OmegaConf.to_container(
            compose(config_name="generate", overrides=["sim=twin_random"]).sim, resolve=True
        )
    sim["target"]["cache_dir"] = str(tmp_path / "cache")
    sim["carpet"] = {"style": "persian", "seed": carpet_seed}
    return sim


def test_scene_draws_are_seeded_and_within_bounds(tmp_path):
    from nser.sim.randomize import draw_scene

    rnd = _random_cfg(tmp_path)["randomize"]
    draws = [draw_scene(rnd, (0, k), 0, 3) for k in range(40)]
    assert draw_scene(rnd, (0, 5), 0, 3) == draws[5]  # seeded
    assert {d.floor for d in draws} == {"procedural", "cars"}  # images skipped: none given
    assert len({d.target_index for d in draws}) == 3
    for d in draws:
        assert -25 <= d.target_hue_deg <= 25 and 0.75 <= d.target_brightness <= 1.25
        assert 0 <= d.distractors <= 6 and 0 <= d.distractor_cars <= 4
        assert 0.4 <= d.light["ambient"] <= 0.75 and d.light["direction"][2] > 0.6
    with pytest.raises(ConfigError, match="randomize.floor"):
        draw_scene({"floor": ["marble"]}, (0,), 0, 1)
    with pytest.raises(ConfigError, match="lo <= hi"):
        draw_scene({"target_hue_deg": [5, -5]}, (0,), 0, 1)


def test_floor_mats_are_drawn_last_and_laid_flat():
    import dataclasses

    from nser.sim.randomize import draw_scene
    from nser.sim.textures import carpet_texture, lay_mats

    base = {"floor": ["procedural", "cars"], "distractors": [0, 6], "target_hue_deg": [-9, 9]}
    for k in range(20):  # mats are drawn last: every other field of a scene stays as it was
        plain = draw_scene(base, (3, k), 0, 4)
        matted = draw_scene({**base, "floor_mats": [2, 5], "mat_side_m": [0.2, 0.4]}, (3, k), 0, 4)
        assert plain.floor_mats == 0 and 2 <= matted.floor_mats <= 5
        assert dataclasses.replace(matted, floor_mats=0, mat_side_m=plain.mat_side_m) == plain
    with pytest.raises(ConfigError, match="floor_mats"):
        draw_scene({"floor_mats": [4, 1]}, (0,), 0, 1)
    floor = carpet_texture("checker", 1, (2.0, 2.0), 40.0)
    rng = np.random.default_rng(0)
    out = lay_mats(floor, rng, 6, 40.0, (0.3, 0.5))
    assert out.shape == floor.shape and out.dtype == np.uint8
    changed = np.abs(out.astype(int) - floor.astype(int)).max(axis=2) > 0
    assert 0.05 < changed.mean() < 0.6  # six mats of 0.3-0.5 m on 4 m², overlapping or clipped
    assert np.array_equal(lay_mats(floor, rng, 0, 40.0), floor)


@pytest.mark.slow
def test_random_twin_varies_scenes_keeps_labels_and_is_deterministic(camera_cfg, tmp_path):
    from nser.sim.twin import Twin

    cam = {**camera_cfg, **SMALL}
    g = (-1.12, 0.0, 1.1, 0.0)
    frames, floors = [], set()
    for k in (0, 1, 2):
        with Twin(_random_cfg(tmp_path, k), cam) as tw:
            fr = tw.render(*g)
            again = tw.render(*g)
            assert np.array_equal(fr.rgb, again.rgb)  # per-frame draws seeded by the view
            other = tw.render(-1.1, 0.05, 1.1, 0.02)
            assert np.abs(other.rgb.astype(int) - fr.rgb.astype(int)).mean() > 1
            assert fr.mask.sum() > 100 and _front_back_ok(
                tw, tw.render(0.0, 1.0, 1.1, -math.pi / 2)
            )
            floors.add(tw.draw.floor)
            frames.append(fr)
    assert np.abs(frames[0].rgb.astype(int) - frames[1].rgb.astype(int)).mean() > 10
    with Twin(_random_cfg(tmp_path, 1), cam) as tw:  # the same seeds: the same scene and frame
        assert np.array_equal(tw.render(*g).rgb, frames[1].rgb)


@pytest.mark.slow
def test_random_twin_lays_mats_on_its_floor_only(camera_cfg, tmp_path):
    from nser.sim.twin import Twin

    cam = {**camera_cfg, **SMALL}
    sim = _random_cfg(tmp_path, 2)
    sim["randomize"].update(floor_mats=[0, 0])
    with Twin(sim, cam) as tw:
        bare, fr = tw.textures[0], tw.render(-1.12, 0.0, 1.1, 0.0)
    sim["randomize"].update(floor_mats=[8, 8], mat_side_m=[0.3, 0.6])
    with Twin(sim, cam) as tw:
        assert tw.draw.floor_mats == 8
        matted, mf = tw.textures[0], tw.render(-1.12, 0.0, 1.1, 0.0)
    assert bare.shape == matted.shape and np.abs(bare.astype(int) - matted.astype(int)).mean() > 1
    assert np.array_equal(fr.mask, mf.mask) and np.array_equal(fr.part, mf.part)  # labels stay


@pytest.mark.slow
def test_target_mesh_list_and_car_distractors(sim_cfg, camera_cfg, tmp_path):
    from nser.sim.twin import Twin

    a, b = tmp_path / "a.glb", tmp_path / "b.glb"
    toy_car(0.4).export(a)
    toy_car(0.4, "-y").export(b)
    sim = _random_cfg(tmp_path, 3)
    sim["target"].update(mesh=[str(a), {"mesh": str(b), "front_axis": "-y"}], length_m=0.45)
    sim["randomize"].update(distractor_cars=[3, 3], distractors=[0, 0])
    seen = set()
    for k in range(4):
        sim["carpet"]["seed"] = k
        with Twin(sim, {**camera_cfg, **SMALL}) as tw:
            seen.add(tw.target_info["source"])
            assert len(tw.scene.distractor_ids) == 3
            assert 2 * tw.scene.car.half_length == pytest.approx(0.45, rel=0.06)
            tw.set_gimbal(90.0)
            fr = tw.render(0.0, 0.0, 7.0, 0.0, rgb=False)  # from above: distractors are not car
            assert np.isfinite(fr.depth[~fr.mask]).any()
    assert seen == {str(a), str(b)}


def test_shifted_twin_applies_its_appearance(sim_cfg, camera_cfg):
    from conftest import CONF
    from hydra import compose, initialize_config_dir
    from omegaconf import OmegaConf

    from nser.sim.twin import Twin

    with initialize_config_dir(config_dir=str(CONF), version_base="1.3"):
        shifted = OmegaConf.to_container(
            compose(config_name="fly", overrides=["sim=twin_shifted"]).sim, resolve=True
        )
    plain = {k: v for k, v in shifted.items() if k != "appearance"}
    cam = {**camera_cfg, **SMALL}
    with Twin(shifted, cam) as ts, Twin(plain, cam) as tp:
        view = (0.0, 1.0, 1.1, -math.pi / 2 + 0.45)  # the car near the image's edge
        a, b = ts.render(*view), tp.render(*view)
        assert a.mask.sum() > 50
        assert not np.array_equal(a.part, b.part)  # the distortion moved the labels
        assert np.array_equal(ts.render(*view, rgb=False).part, a.part)

        # noise: neighbouring pixels differ more than in the clean frame
        def rough(im):
            return np.abs(np.diff(im.astype(int), axis=1)).mean()

        assert rough(a.rgb) > rough(b.rgb)


def test_job_config_check_names_bad_scene_files(sim_cfg, camera_cfg, tmp_path):
    """Every job checks the scene files at its start (nser.app.schema), before any work."""
    from nser.app.schema import validate_config

    cfg = {"sim": copy.deepcopy(sim_cfg), "camera": dict(camera_cfg)}
    validate_config(cfg)  # the default scene: nothing to read
    cfg["camera"]["calibration"] = str(tmp_path / "none.yaml")
    with pytest.raises(ConfigError, match="camera.calibration=.*does not exist"):
        validate_config(cfg)
