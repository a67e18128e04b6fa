"""The digital twin: intrinsics, ground truth agreement, goal view, drone model, environment."""

from __future__ import annotations

import math

import numpy as np
import pytest

from nser.core.errors import ConfigError
from nser.geometry.camera import Intrinsics, world_to_camera
from nser.geometry.obb import PART_BACK, PART_FRONT
from nser.sim.drone import DroneParams, DroneState, KinematicDrone
from nser.sim.poses import POSE_NAMES, Pose2D, jitter, start_pose
from nser.sim.textures import CARPET_STYLES, carpet_texture


def test_focal_length_matches_anafi(twin):
    assert Intrinsics.from_hfov(640, 360, 69.0).f == pytest.approx(465.6, abs=0.05)
    assert twin.intr.f == pytest.approx(465.603, abs=0.01)
    assert twin.intr.hfov_deg == pytest.approx(69.0)
    assert twin.intr.scaled(0.5).f == pytest.approx(232.8, abs=0.05)
    # pybullet's fov is vertical: 42.27° at 640x360
    assert twin.intr.vfov_deg == pytest.approx(42.27, abs=0.02)


def _centroid(mask):
    v, u = np.nonzero(mask)
    return np.array([u.mean() + 0.5, v.mean() + 0.5])


@pytest.mark.parametrize("name", POSE_NAMES)
def test_parts_partition_mask_and_face_the_front(twin, sim_cfg, name):
    p = start_pose(name, sim_cfg["poses"])
    fr = twin.render(p.x, p.y, 1.1, p.yaw, rgb=False)
    front, back = fr.part == PART_FRONT, fr.part == PART_BACK
    assert front.sum() > 50 and back.sum() > 50
    assert not (front & back).any()
    assert np.array_equal(front | back, fr.mask)
    # the front part's centroid lies toward the projection of the car's front point
    car = twin.scene.car
    pts = np.array([[car.half_length, 0, car.height / 2], [-car.half_length, 0, car.height / 2]])
    uv = fr.intr.project(world_to_camera(pts, fr.cam_pos, fr.R_wc))
    cf, cb = _centroid(front), _centroid(back)
    assert np.linalg.norm(cf - uv[0]) < np.linalg.norm(cf - uv[1])
    assert np.linalg.norm(cb - uv[1]) < np.linalg.norm(cb - uv[0])


@pytest.mark.parametrize("name", [*POSE_NAMES, "goal"])
def test_projected_car_centre_inside_mask(twin, sim_cfg, name):
    p = Pose2D.from_cfg(sim_cfg["goal"]) if name == "goal" else start_pose(name, sim_cfg["poses"])
    fr = twin.render(p.x, p.y, 1.1, p.yaw, rgb=False)
    centre = np.array([[0.0, 0.0, twin.scene.car.height / 2]])
    u, v = fr.intr.project(world_to_camera(centre, fr.cam_pos, fr.R_wc))[0]
    assert fr.mask[int(v), int(u)]


def test_goal_view_from_behind_centred_at_authors_size(twin, sim_cfg):
    g = Pose2D.from_cfg(sim_cfg["goal"])
    fr = twin.render(g.x, g.y, 1.1, g.yaw, rgb=True)
    v, u = np.nonzero(fr.mask)
    w, h = u.max() - u.min() + 1, v.max() - v.min() + 1
    assert 42 <= w <= 52 and 50 <= h <= 70, (w, h)  # authors: ≈ 47 × 67 px
    assert abs((u.max() + u.min()) / 2 - 320) < 8 and abs((v.max() + v.min()) / 2 - 165) < 12
    # seen from behind: the front is farther, i.e. higher in the image
    assert _centroid(fr.part == PART_FRONT)[1] < _centroid(fr.part == PART_BACK)[1]
    assert fr.rgb.shape == (360, 640, 3) and fr.rgb.dtype == np.uint8


@pytest.mark.slow
def test_high_quality_supersampled_ground_truth_agrees(sim_cfg, camera_cfg):
    from nser.sim.twin import Twin

    cam = dict(camera_cfg, width=320, height=180)
    with Twin(sim_cfg, cam, quality="high") as hi, Twin(sim_cfg, cam, quality="low") as lo:
        g = Pose2D.from_cfg(sim_cfg["goal"])
        fh, fl = hi.render(g.x, g.y, 1.1, g.yaw), lo.render(g.x, g.y, 1.1, g.yaw)
        assert fh.rgb.shape == (180, 320, 3)
        assert np.array_equal((fh.part == 1) | (fh.part == 2), fh.mask)
        inter = (fh.mask & fl.mask).sum()
        assert inter / (fh.mask | fl.mask).sum() > 0.8  # same car, same place


def test_gimbal_range_is_checked(twin):
    with pytest.raises(ConfigError, match="gimbal"):
        twin.set_gimbal(20.0)
    with pytest.raises(ConfigError, match="gimbal"):
        twin.set_gimbal(95.0)


def test_unknown_pose_is_a_clear_error(sim_cfg):
    with pytest.raises(ConfigError, match="known poses"):
        start_pose("behind", sim_cfg["poses"])


def test_jitter_is_seeded(sim_cfg):
    p = start_pose("left", sim_cfg["poses"])
    a = jitter(p, np.random.default_rng(3), 0.05, 3.0)
    b = jitter(p, np.random.default_rng(3), 0.05, 3.0)
    c = jitter(p, np.random.default_rng(4), 0.05, 3.0)
    assert a == b and a != c


def test_textures_are_seeded_and_distinct():
    a = carpet_texture("shag", 1, pixels_per_m=20)
    assert np.array_equal(a, carpet_texture("shag", 1, pixels_per_m=20))
    assert not np.array_equal(a, carpet_texture("shag", 2, pixels_per_m=20))
    assert a.shape == (80, 100, 3)
    assert len({carpet_texture(s, 1, pixels_per_m=20).tobytes() for s in CARPET_STYLES}) == len(
        CARPET_STYLES
    )


def test_drone_model_speeds_lag_and_yaw_sign():
    p = DroneParams()
    d = KinematicDrone(p, DroneState(0, 0, 1.1, 0.0))
    d.step([0, 100, 0], 0.3)  # one time constant: 63 % of the target speed
    assert d.s.v_forward == pytest.approx(2.0 * (1 - math.exp(-1)), rel=0.02)
    d.step([0, 100, 0], 3.0)
    assert d.s.v_forward == pytest.approx(2.0, rel=1e-3) and d.s.x > 5.0 and abs(d.s.y) < 1e-9
    d = KinematicDrone(p, DroneState(0, 0, 1.1, 0.0))
    d.step([50, 0, 0], 3.0)  # roll right at 1 m/s: heading +x, right is -y
    assert d.s.y < -2.5 and abs(d.s.x) < 1e-9
    d = KinematicDrone(DroneParams(tau_yaw=0.0), DroneState(0, 0, 1.1, 0.0))
    d.step([0, 0, 50], 1.0)  # + yaw = clockwise seen from above: heading decreases at 30°/s
    assert math.degrees(d.s.yaw) == pytest.approx(-30.0, abs=0.1)
    assert d.s.z == pytest.approx(1.1)


def test_drone_params_are_validated():
    with pytest.raises(ConfigError, match="max_speed"):
        DroneParams(max_speed=0)


def test_gym_env_reset_and_step(sim_cfg, camera_cfg, drone_cfg):
    from nser.sim.env import TwinEnv

    env = TwinEnv(sim_cfg, dict(camera_cfg, width=160, height=90), drone_cfg, max_steps=3)
    try:
        obs, info = env.reset(seed=0, options={"pose": "left"})
        assert obs["rgb"].shape == (90, 160, 3) and obs["part"].shape == (90, 160)
        assert env.observation_space.contains(obs)
        obs2, reward, terminated, truncated, info2 = env.step(np.array([0, 50, 0]))
        assert info2["t"] == pytest.approx(0.15) and reward < 0 and not terminated and not truncated
        env.step([0, 0, 0])
        *_, truncated = env.step([0, 0, 0])[:4]
        assert truncated
        o1, _ = env.reset(seed=5, options={"pose": "left"})
        o2, _ = env.reset(seed=5, options={"pose": "left"})
        assert np.array_equal(o1["pose"], o2["pose"])
    finally:
        env.close()


def test_shifted_twin_keeps_ground_truth_aligned(sim_cfg, camera_cfg):
    from conftest import CONF
    from hydra import compose, initialize_config_dir
    from omegaconf import OmegaConf

    from nser.sim.twin import Twin

    with initialize_config_dir(config_dir=str(CONF), version_base="1.3"):
        shifted = OmegaConf.to_container(
            compose(config_name="fly", overrides=["sim=twin_shifted"]).sim, resolve=True
        )
    cam = dict(camera_cfg, width=320, height=180)
    with Twin(shifted, cam) as ts, Twin(sim_cfg, cam) as tw:
        g = Pose2D.from_cfg(sim_cfg["goal"])
        a, b = ts.render(g.x, g.y, 1.1, g.yaw), tw.render(g.x, g.y, 1.1, g.yaw)
        assert np.array_equal((a.part == 1) | (a.part == 2), a.mask)
        assert np.abs(a.rgb.astype(int) - b.rgb.astype(int)).mean() > 10  # a real appearance shift
        inter = (a.mask & b.mask).sum() / (a.mask | b.mask).sum()
        assert inter > 0.6  # the same car, slightly displaced by the lens distortion
        # the car's pixels in the shifted frame are car-coloured (GT warped with the image)
        assert a.rgb[a.mask][:, 2].mean() > a.rgb[~a.mask][:, 2].mean()


@pytest.mark.parametrize("name", ["goal", "front_left", "left"])
def test_annotation_part_labels_follow_the_papers_rule(sim_cfg, camera_cfg, name):
    """``sim.part_labels=annotation`` (the default): the same car pixels as ``body`` labels,
    split by a straight line across the mask's centroid square to the on-screen nose, as
    ``nser.annotate`` labels real frames."""
    from nser.sim.twin import Twin

    assert sim_cfg["part_labels"] == "annotation"
    p = Pose2D.from_cfg(sim_cfg["goal"]) if name == "goal" else start_pose(name, sim_cfg["poses"])
    cam = dict(camera_cfg, width=320, height=180)
    with Twin(dict(sim_cfg, part_labels="body"), cam) as body, Twin(sim_cfg, cam) as ann:
        b, a = (t.render(p.x, p.y, 1.1, p.yaw, rgb=False) for t in (body, ann))
    assert np.array_equal(a.mask, b.mask)
    front, back = a.part == PART_FRONT, a.part == PART_BACK
    assert front.sum() > 20 and back.sum() > 20
    # a straight split across the centroid: some line through it puts every front pixel on one
    # side and every back pixel on the other, square to the car's axis as it runs on screen there
    v, u = np.nonzero(a.mask)
    c = np.array([u.mean(), v.mean()])
    angles = np.radians(np.arange(0.0, 360.0, 0.25))
    normals = np.stack([np.cos(angles), np.sin(angles)], 1)
    side = (np.stack([u, v], 1) - c) @ normals.T > 0  # (pixels, angles)
    wrong = (side != (a.part[v, u] == PART_FRONT)[:, None]).mean(0)
    assert wrong.min() < 0.005
    d = normals[int(wrong.argmin())]
    ground = np.array([[0.0, 0.0, 0.0], [0.1, 0.0, 0.0]])  # the car's axis, nose toward +x
    axis = np.diff(a.intr.project(world_to_camera(ground, a.cam_pos, a.R_wc)), axis=0)[0]
    assert float(d @ axis) / np.linalg.norm(axis) > math.cos(math.radians(10))
    fv, fu = np.nonzero(front)
    # the front is the same end as the twin's body labels name
    bf = np.argwhere(b.part == PART_FRONT)[:, ::-1].mean(0) - c
    af = np.array([fu.mean(), fv.mean()]) - c
    assert float(bf @ af) > 0
    if name == "goal":  # seen from behind, the two rules disagree: the roof's parallax
        inter = (front & (b.part == PART_FRONT)).sum() / (front | (b.part == PART_FRONT)).sum()
        assert inter < 0.9


def test_unknown_part_labels_are_a_clear_error(sim_cfg, camera_cfg):
    from nser.sim.twin import Twin

    with pytest.raises(ConfigError, match="sim.part_labels"):
        Twin(dict(sim_cfg, part_labels="click"), camera_cfg)
