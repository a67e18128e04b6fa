"""IBVS: interaction matrices, depth models, control laws, sign conventions and PCMD conversion."""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from hypothesis.extra.numpy import arrays

from nser.geometry.camera import Intrinsics
from nser.ibvs import (
    CommandConfig,
    GainSchedule,
    IBVSController,
    classical_ibvs,
    constant_depth,
    full_interaction,
    pcmd_to_velocity,
    point_depths,
    reduced_ibvs,
    reduced_interaction,
    to_pcmd,
)
from nser.ibvs.commands import _UNCLAMPED_GUARD as UNCLAMPED_GUARD
from nser.ibvs.law import MAX_COND, condition_number

SIMPLE = Intrinsics(640, 360, 500.0, 320.0, 180.0)  # round numbers for hand computations
ANAFI = Intrinsics(640, 360, 465.603, 320.0, 180.0)  # docs/design.md


def box(cx: float, cy: float, w: float, h: float) -> np.ndarray:
    """Axis-aligned box corners, clockwise on screen from the top-left."""
    return np.array(
        [
            [cx - w / 2, cy - h / 2],
            [cx + w / 2, cy - h / 2],
            [cx + w / 2, cy + h / 2],
            [cx - w / 2, cy + h / 2],
        ]
    )


def rotate_about(points: np.ndarray, centre: np.ndarray, alpha: float) -> np.ndarray:
    """Rotate in image coordinates (y down): alpha > 0 turns clockwise on screen."""
    c, s = math.cos(alpha), math.sin(alpha)
    return (points - centre) @ np.array([[c, -s], [s, c]]).T + centre


# ---------------------------------------------------------------- interaction matrices

POINT = np.array([[420.0, 130.0]])  # ū = 100, v̄ = −50 with SIMPLE


def test_reduced_interaction_hand_computed() -> None:
    L = reduced_interaction(POINT, SIMPLE, 2.0)  # noqa: N806
    # f/Z = 250; rows [−f/Z, 0, v̄] and [0, −f/Z, −ū]
    assert np.allclose(L, [[-250.0, 0.0, -50.0], [0.0, -250.0, -100.0]])


def test_full_interaction_hand_computed() -> None:
    L = full_interaction(POINT, SIMPLE, 2.0)  # noqa: N806
    # ū/Z = 50, ūv̄/f = −10, (f²+ū²)/f = 520, v̄/Z = −25, (f²+v̄²)/f = 505
    expected = [
        [-250.0, 0.0, 50.0, -10.0, -520.0, -50.0],
        [0.0, -250.0, -25.0, 505.0, 10.0, -100.0],
    ]
    assert np.allclose(L, expected)


def test_reduced_is_the_full_matrix_without_vz_wx_wy() -> None:
    pts = box(300.0, 200.0, 40.0, 60.0)
    z = np.array([1.0, 1.5, 2.0, 2.5])
    assert np.allclose(
        reduced_interaction(pts, SIMPLE, z), full_interaction(pts, SIMPLE, z)[:, [0, 1, 5]]
    )


def test_stacking_shapes_and_order() -> None:
    pts = box(320.0, 180.0, 40.0, 60.0)
    Lr = reduced_interaction(pts, SIMPLE, np.ones(4))  # noqa: N806
    Lf = full_interaction(pts, SIMPLE, 1.0)  # noqa: N806
    assert Lr.shape == (8, 3) and Lf.shape == (8, 6)
    # Rows 2i, 2i+1 belong to point i: the third point (340, 210) has ū = 20, v̄ = 30.
    assert np.allclose(Lr[4:6], [[-500.0, 0.0, 30.0], [0.0, -500.0, -20.0]])
    with pytest.raises(ValueError, match="one per point"):
        reduced_interaction(pts, SIMPLE, [1.0, 2.0])


def test_constant_depth_formula() -> None:
    # x_n = 0.2, y_n = −0.1 → Z = z0·sqrt(1.05)
    assert constant_depth(POINT, SIMPLE, z0=2.0) == pytest.approx([2.0 * math.sqrt(1.05)])
    assert constant_depth([[320.0, 180.0]], SIMPLE) == pytest.approx([1.0])


def test_ground_plane_depth_at_image_centre() -> None:
    h, theta = 1.1, math.radians(45.0)
    z = point_depths([[320.0, 180.0]], SIMPLE, "ground_plane", height=h, pitch_down=theta)
    assert z == pytest.approx([h / math.sin(theta)])  # 1.5556 m
    # A point lower in the image is closer: Z = h / (sin θ + y cos θ) with y = 0.2.
    z = point_depths([[320.0, 280.0]], SIMPLE, "ground_plane", height=h, pitch_down=theta)
    assert z == pytest.approx([h / (math.sin(theta) + 0.2 * math.cos(theta))])


def test_ground_plane_above_horizon_falls_back_to_constant() -> None:
    pts = np.array([[320.0, 0.0], [320.0, 300.0]])  # y_n = −0.36 is above a 0.1 rad horizon
    z = point_depths(pts, SIMPLE, "ground_plane", z0=1.0, height=1.1, pitch_down=0.1)
    assert np.all(np.isfinite(z)) and np.all(z > 0)
    assert z[0] == pytest.approx(constant_depth(pts[:1], SIMPLE)[0])
    assert z[1] == pytest.approx(1.1 / (math.sin(0.1) + 0.24 * math.cos(0.1)))


def test_point_depths_validation() -> None:
    with pytest.raises(ValueError, match=r"'stereo'.*constant.*ground_plane"):
        point_depths(POINT, SIMPLE, "stereo")
    with pytest.raises(ValueError, match="height"):
        point_depths(POINT, SIMPLE, "ground_plane")
    z = point_depths([[np.nan, 1.0]], SIMPLE, "constant", z0=1.5)
    assert z == pytest.approx([1.5])  # unusable points get z0, never NaN


# ---------------------------------------------------------------- control law

GOAL = box(320.0, 180.0, 40.0, 50.0)  # centred on the principal point: the axes decouple
Z_GOAL = math.sqrt(1.0 + (20.0**2 + 25.0**2) / 500.0**2)  # constant depth of every corner


def test_zero_error_gives_zero_velocity() -> None:
    for law in (reduced_ibvs, classical_ibvs):
        out = law(GOAL, GOAL, SIMPLE)
        assert np.array_equal(out.v, np.zeros(3))
        assert out.error_norm == 0.0 and out.error.shape == (8,)


def test_pure_translation_hand_computed() -> None:
    """Points 40 px right of their goal: ‖e‖ = 80 px (far gains), vx = λ·d·Z/f.

    L is evaluated at the *current* points; centred on the principal point its columns are
    orthogonal, so the least-squares solution decouples.
    """
    out = reduced_ibvs(GOAL, GOAL - [40.0, 0.0], SIMPLE)
    assert out.error_norm == pytest.approx(80.0)
    assert np.allclose(out.gains, GainSchedule().far)
    assert out.v == pytest.approx([0.75 * 40.0 * Z_GOAL / 500.0, 0.0, 0.0], abs=1e-12)
    assert np.array_equal(to_pcmd(out.v), [3, 0, 0])  # 100·0.0601/2 = 3.006 %


def test_gain_switch_at_60px_scaled_with_width() -> None:
    sched = GainSchedule()
    near = reduced_ibvs(GOAL + [29.5, 0.0], GOAL, SIMPLE)  # ‖e‖ = 59
    far = reduced_ibvs(GOAL + [30.5, 0.0], GOAL, SIMPLE)  # ‖e‖ = 61
    assert np.allclose(near.gains, sched.near) and np.allclose(far.gains, sched.far)
    assert sched.threshold(640) == 60.0 and sched.threshold(1280) == 120.0
    big = SIMPLE.scaled(2.0)
    out = reduced_ibvs(2 * GOAL + [50.0, 0.0], 2 * GOAL, big)  # ‖e‖ = 100 < 120 at 1280 px
    assert np.allclose(out.gains, sched.near)
    assert np.allclose(sched.select(100.0, 640), sched.far)


def test_cond_at_goal_like_box() -> None:
    goal = box(320.0, 165.0, 45.0, 55.0)
    out = reduced_ibvs(goal, goal, ANAFI)
    print(f"cond(L) at a 45x55 px goal box: {out.cond:.2f}")  # ≈ 13; ≈ 11.5 at 45×67 px
    assert 3.0 < out.cond < 40.0
    classical = classical_ibvs(goal, goal, ANAFI)
    print(f"cond(L) of the full 8x6 matrix there: {classical.cond:.3g}")
    assert math.isfinite(classical.cond) and classical.cond > out.cond


def test_condition_number_is_capped() -> None:
    same = np.tile([[400.0, 100.0]], (4, 1))  # rank-deficient L
    L = reduced_interaction(same, SIMPLE, 1.0)  # noqa: N806
    assert condition_number(L) == MAX_COND
    assert condition_number(np.full((8, 3), np.inf)) == MAX_COND


def test_sign_target_right_of_goal_rolls_right() -> None:
    step = IBVSController(SIMPLE, GOAL).compute(GOAL + [40.0, 0.0])
    assert step.valid and step.v[0] > 0 and step.pcmd[0] > 0  # roll + = right


def test_sign_target_below_goal_pitches_back() -> None:
    """Too close: the car sits lower in the image than at the goal; camera +y is down/backwards."""
    step = IBVSController(SIMPLE, GOAL).compute(GOAL + [0.0, 40.0])
    assert step.v[1] > 0 and step.pcmd[1] < 0  # pitch + = forward, so back is negative
    assert step.pcmd[0] == 0 and step.pcmd[2] == 0


def test_sign_image_rotation_gives_clockwise_yaw() -> None:
    """Points turned clockwise on screen from their goal → ωz > 0 → yaw > 0 (clockwise from above).

    Why: the reduced model says u̇ = v̄·ωz, v̇ = −ū·ωz, so ωz > 0 moves a point below the centre to
    the right and one right of it up: features turn *counterclockwise* on screen, which undoes a
    clockwise offset. For points at radius r turned by α, the least-squares solution is exactly
    ωz = λω·sin α. Physically +ωz is right-handed about the optical axis, which points forward and
    down, so it has a component about world −z: a clockwise yaw seen from above, PCMD yaw > 0.
    """
    goal = box(320.0, 180.0, 80.0, 100.0)
    alpha = math.radians(30.0)
    pts = rotate_about(goal, np.array([320.0, 180.0]), alpha)
    out = reduced_ibvs(pts, goal, SIMPLE)
    assert out.error_norm > 60.0  # far gains
    assert out.v == pytest.approx([0.0, 0.0, 0.345 * math.sin(alpha)], abs=1e-12)
    yaw_pct = 100.0 * 0.345 * 0.5 / math.radians(60.0)  # 16.47 %
    assert np.array_equal(to_pcmd(out.v), [0, 0, round(yaw_pct)])
    back = reduced_ibvs(rotate_about(goal, np.array([320.0, 180.0]), -alpha), goal, SIMPLE)
    assert back.v[2] < 0  # counterclockwise offset → counterclockwise yaw


def test_classical_executes_vx_vy_wz_of_the_full_screw() -> None:
    pts = rotate_about(GOAL, np.array([320.0, 180.0]), 0.2) + [15.0, -10.0]
    out = classical_ibvs(pts, GOAL, SIMPLE)
    assert out.v_full.shape == (6,) and out.gains.shape == (6,)
    assert np.array_equal(out.v, out.v_full[[0, 1, 5]])
    g = GainSchedule().near if out.error_norm < 60 else GainSchedule().far
    assert np.allclose(out.gains, [g[0], g[1], g[0], g[2], g[2], g[2]])
    step = IBVSController(SIMPLE, GOAL, mode="classical").compute(pts)
    assert step.valid and np.array_equal(step.v, out.v)


def test_ground_plane_law_runs() -> None:
    ctrl = IBVSController(
        ANAFI, GOAL, depth_model="ground_plane", height=1.1, pitch_down=math.radians(45.0)
    )
    step = ctrl.compute(GOAL + [40.0, 0.0])
    assert step.valid and step.pcmd[0] > 0


# ---------------------------------------------------------------- controller


def test_controller_target_lost() -> None:
    step = IBVSController(SIMPLE, GOAL).compute(None)
    assert not step.valid and step.reason == "lost"
    assert np.array_equal(step.pcmd, [0, 0, 0]) and np.array_equal(step.v, [0.0, 0.0, 0.0])
    assert step.error is None and step.error_norm is None  # no fake 0 px error


def test_controller_non_finite_points() -> None:
    pts = GOAL.copy()
    pts[2, 1] = np.nan
    step = IBVSController(SIMPLE, GOAL).compute(pts)
    assert not step.valid and step.reason == "non_finite" and not step.pcmd.any()


def test_controller_validation() -> None:
    with pytest.raises(ValueError, match="mode"):
        IBVSController(SIMPLE, GOAL, mode="hybrid")
    with pytest.raises(ValueError, match="depth_model"):
        IBVSController(SIMPLE, GOAL, depth_model="lidar")
    with pytest.raises(ValueError, match="height"):
        IBVSController(SIMPLE, GOAL, depth_model="ground_plane")
    with pytest.raises(ValueError, match="goal"):
        IBVSController(SIMPLE, np.full((4, 2), np.inf))
    with pytest.raises(ValueError, match="shape"):
        IBVSController(SIMPLE, GOAL).compute(GOAL[:3])
    with pytest.raises(ValueError, match="far"):
        GainSchedule(far=(1.0, 1.0))


def _limits(cfg: CommandConfig) -> np.ndarray:
    """What |PCMD| may reach: the clamps, or, unclamped (the authors'), the overflow guard."""
    return np.full(3, UNCLAMPED_GUARD) if cfg.bounds is None else np.asarray(cfg.bounds)


def _assert_safe(step, cfg: CommandConfig) -> None:
    assert np.all(np.isfinite(step.v))
    assert step.pcmd.dtype.kind == "i" and step.pcmd.shape == (3,)
    assert np.all(np.abs(step.pcmd) <= _limits(cfg))
    if step.valid:
        assert np.all(np.isfinite(step.error)) and math.isfinite(step.error_norm)
        assert math.isfinite(step.cond)
    else:
        assert not step.pcmd.any()


CONTROLLERS = [
    IBVSController(SIMPLE, GOAL),
    IBVSController(SIMPLE, GOAL, mode="classical"),
    IBVSController(ANAFI, GOAL, depth_model="ground_plane", height=1.1, pitch_down=0.3),
    IBVSController(SIMPLE, GOAL, command_cfg=CommandConfig(bounds=(30, 20, 10))),
    IBVSController(SIMPLE, GOAL, mode="classical", command_cfg=CommandConfig.authors()),
]

coords = st.floats(-1e4, 1e4, allow_nan=False)
any_float = st.floats(allow_nan=True, allow_infinity=True)
huge = st.floats(-1e300, 1e300, allow_nan=False)


@settings(max_examples=150, deadline=None)
@given(pts=arrays(np.float64, (4, 2), elements=coords))
def test_property_random_points(pts: np.ndarray) -> None:
    for ctrl in CONTROLLERS:
        step = ctrl.compute(pts)
        assert step.valid
        _assert_safe(step, ctrl.command_cfg)


@settings(max_examples=150, deadline=None)
@given(pts=arrays(np.float64, (4, 2), elements=any_float | huge))
def test_property_hostile_points(pts: np.ndarray) -> None:
    for ctrl in CONTROLLERS:
        _assert_safe(ctrl.compute(pts), ctrl.command_cfg)


@settings(max_examples=100, deadline=None)
@given(p=arrays(np.float64, (2,), elements=coords | huge))
def test_property_degenerate_all_equal(p: np.ndarray) -> None:
    pts = np.tile(p, (4, 1))
    for ctrl in CONTROLLERS:
        _assert_safe(ctrl.compute(pts), ctrl.command_cfg)


@settings(max_examples=100, deadline=None)
@given(
    p0=arrays(np.float64, (2,), elements=coords),
    d=arrays(np.float64, (2,), elements=st.floats(-1e3, 1e3)),
    t=arrays(np.float64, (4,), elements=st.floats(-10.0, 10.0)),
)
def test_property_collinear(p0: np.ndarray, d: np.ndarray, t: np.ndarray) -> None:
    pts = p0 + t[:, None] * d
    for ctrl in CONTROLLERS:
        step = ctrl.compute(pts)
        assert step.valid
        _assert_safe(step, ctrl.command_cfg)


def test_collinear_and_coincident_give_finite_least_norm_commands() -> None:
    line = np.array([[300.0, 180.0], [310.0, 180.0], [320.0, 180.0], [330.0, 180.0]])
    for pts in (line, np.tile([[400.0, 100.0]], (4, 1)), np.tile([[320.0, 180.0]], (4, 1))):
        step = IBVSController(SIMPLE, GOAL).compute(pts)
        assert step.valid and np.all(np.isfinite(step.v)) and np.all(np.abs(step.v) < 10.0)


# ---------------------------------------------------------------- commands


def test_command_scales() -> None:
    cfg = CommandConfig(yaw_dead_zone=0.0)
    assert np.array_equal(to_pcmd([1.0, 0.0, 0.0], cfg), [50, 0, 0])  # 2 m/s = 100 %
    assert np.array_equal(to_pcmd([0.0, 1.0, 0.0], cfg), [0, -50, 0])  # +vy (down/back) → back
    assert np.array_equal(to_pcmd([0.0, 0.0, math.radians(30.0)], cfg), [0, 0, 50])  # 60°/s
    assert np.allclose(pcmd_to_velocity([50, -50, 50], cfg), [1.0, 1.0, math.radians(30.0)])


def test_yaw_dead_zone() -> None:
    per_pct = math.radians(60.0) / 100.0  # rad/s per yaw %
    assert to_pcmd([0.0, 0.0, 3.0 * per_pct])[2] == 0  # below the default 4 %
    assert to_pcmd([0.0, 0.0, 4.0 * per_pct])[2] == 4
    assert to_pcmd([0.0, 0.0, -6.0 * per_pct])[2] == -6
    assert to_pcmd([0.0, 0.0, -6.0 * per_pct], CommandConfig.authors())[2] == 0  # 8 %
    assert to_pcmd([0.0, 0.0, 9.0 * per_pct], CommandConfig.authors())[2] == 9
    assert to_pcmd([0.01, 0.0, 0.0], CommandConfig.authors())[0] == 1  # dead zone: yaw only


def test_rounding_modes() -> None:
    sym, ceil = CommandConfig(), CommandConfig(rounding="ceil")
    v = [0.05, -0.05, 0.0]  # roll 2.5 %, pitch +2.5 %
    assert np.array_equal(to_pcmd(v, sym), [3, 3, 0])
    assert np.array_equal(to_pcmd([-0.05, 0.05, 0.0], sym), [-3, -3, 0])  # half away from zero
    assert np.array_equal(to_pcmd(v, ceil), [3, 3, 0])
    assert np.array_equal(to_pcmd([-0.05, 0.05, 0.0], ceil), [-2, -2, 0])  # ceil(−2.5) = −2
    assert np.array_equal(to_pcmd([0.008, -0.008, 0.0], sym), [0, 0, 0])  # 0.4 %
    assert np.array_equal(to_pcmd([0.008, -0.008, 0.0], ceil), [1, 1, 0])  # ceil(0.4) = 1


def test_clamps() -> None:
    assert np.array_equal(to_pcmd([10.0, -10.0, 100.0]), [100, 100, 100])
    assert np.array_equal(to_pcmd([-10.0, 10.0, -100.0]), [-100, -100, -100])
    cfg = CommandConfig(bounds=(30, 20, 10))
    assert np.array_equal(to_pcmd([10.0, 10.0, -10.0], cfg), [30, -20, -10])
    assert np.array_equal(to_pcmd([1e308, -1e308, 1e308], cfg), [30, 20, 10])


def test_non_finite_velocity_gives_zero_command() -> None:
    for v in ([np.nan, 0.0, 0.0], [0.0, np.inf, 0.0], [0.0, 0.0, -np.inf]):
        assert np.array_equal(to_pcmd(v), [0, 0, 0])
    assert to_pcmd([1.0, 0.0, 0.0]).dtype.kind == "i"


@pytest.mark.parametrize(
    ("kwargs", "field"),
    [
        ({"max_speed": 0.0}, "max_speed"),
        ({"max_speed": float("nan")}, "max_speed"),
        ({"max_yaw_rate_deg": -5.0}, "max_yaw_rate_deg"),
        ({"yaw_dead_zone": 101.0}, "yaw_dead_zone"),
        ({"rounding": "floor"}, "rounding"),
        ({"bounds": (100, 100)}, "bounds"),
        ({"bounds": (100, 150, 100)}, "bounds"),
        ({"dead_zone_test": "before"}, "dead_zone_test"),
        ({"small_velocity": (0.005, 0.002)}, "small_velocity"),
        ({"small_velocity": (0.0, 0.002)}, "small_velocity"),
        ({"small_velocity": (0.002,)}, "small_velocity"),
    ],
)
def test_command_config_validation(kwargs: dict, field: str) -> None:
    with pytest.raises(ValueError, match=field):
        CommandConfig(**kwargs)


@settings(max_examples=300, deadline=None)
@given(v=arrays(np.float64, (3,), elements=any_float))
def test_property_to_pcmd_is_bounded_int(v: np.ndarray) -> None:
    for cfg in (CommandConfig(), CommandConfig.authors(), CommandConfig(bounds=(5, 0, 50))):
        cmd = to_pcmd(v, cfg)
        assert cmd.dtype.kind == "i" and np.all(np.abs(cmd) <= _limits(cfg))


@given(p=arrays(np.int64, (3,), elements=st.integers(-100, 100)))
def test_property_pcmd_round_trip(p: np.ndarray) -> None:
    cfg = CommandConfig(yaw_dead_zone=0.0)
    assert np.array_equal(to_pcmd(pcmd_to_velocity(p, cfg), cfg), p)


# ---------------------------------------------------------------- the authors' conversion

YAW_PCT = math.radians(60.0) / 100.0  # rad/s per yaw % (60°/s at 100 %)

# (rule, (vx, vy, ωz), the authors' [roll, pitch, yaw]) — computed by hand from their rule.
AUTHORS_CASES = [
    # roll = ceil(100·vx/2), pitch = ceil(−100·vy/2): ceil, not half away from zero
    ("ceil roll +", (0.0601, 0.0, 0.0), (4, 0, 0)),  # ceil(3.005)
    ("ceil roll −", (-0.0601, 0.0, 0.0), (-3, 0, 0)),  # ceil(−3.005)
    ("ceil pitch, vy > 0 → back", (0.0, 0.0601, 0.0), (0, -3, 0)),  # ceil(−3.005)
    ("ceil pitch, vy < 0 → forward", (0.0, -0.0601, 0.0), (0, 4, 0)),  # ceil(3.005)
    ("tiny +vx ceils to 1 (below the band)", (0.0019, 0.0, 0.0), (1, 0, 0)),
    ("tiny −vx ceils to 0 (below the band)", (-0.0019, 0.0, 0.0), (0, 0, 0)),
    # small-velocity rule: 0.002 ≤ |v| ≤ 0.005 m/s → roll sign(vx), pitch +1 for vy < 0 else −1
    ("band roll +", (0.003, 0.0, 0.0), (1, 0, 0)),
    ("band roll − (ceil would give 0)", (-0.003, 0.0, 0.0), (-1, 0, 0)),
    ("band roll lower edge", (-0.002, 0.0, 0.0), (-1, 0, 0)),
    ("band roll upper edge", (-0.005, 0.0, 0.0), (-1, 0, 0)),
    ("above the band: ceil again", (-0.0051, 0.0, 0.0), (0, 0, 0)),  # ceil(−0.255)
    ("band pitch, vy > 0 (ceil would give 0)", (0.0, 0.003, 0.0), (0, -1, 0)),
    ("band pitch, vy < 0", (0.0, -0.003, 0.0), (0, 1, 0)),
    ("band on both axes", (-0.004, 0.004, 0.0), (-1, -1, 0)),
    # yaw = 100·ωz/60°/s; dead zone |yaw| < 8 on the unrounded value, then ceil
    ("yaw 7.6 %: dead zone before ceil", (0.0, 0.0, 7.6 * YAW_PCT), (0, 0, 0)),  # ceil → 8
    ("yaw −7.9 %: dead zone", (0.0, 0.0, -7.9 * YAW_PCT), (0, 0, 0)),
    ("yaw 8.3 % ceils up", (0.0, 0.0, 8.3 * YAW_PCT), (0, 0, 9)),
    ("yaw −8.3 % ceils toward 0", (0.0, 0.0, -8.3 * YAW_PCT), (0, 0, -8)),
    ("dead zone is yaw only", (0.002, -0.002, 7.0 * YAW_PCT), (1, 1, 0)),
    # no clamp: the conversion keeps commands beyond ±100 % (the sender saturates them)
    ("no clamp roll", (3.0, 0.0, 0.0), (150, 0, 0)),
    ("no clamp pitch", (0.0, -5.0, 0.0), (0, 250, 0)),
    ("no clamp yaw", (0.0, 0.0, -2.5 * 100 * YAW_PCT), (0, 0, -250)),
    # ours: a non-finite law output is a hover (their ceil would raise)
    ("non-finite → hover", (np.nan, 0.1, 0.1), (0, 0, 0)),
]


@pytest.mark.parametrize(
    ("rule", "v", "expected"), AUTHORS_CASES, ids=[c[0] for c in AUTHORS_CASES]
)
def test_authors_conversion_table(rule: str, v: tuple, expected: tuple) -> None:
    assert to_pcmd(v, CommandConfig.authors()).tolist() == list(expected), rule


def test_authors_rules_differ_from_ours_where_they_should() -> None:
    """Each of the authors' rules changes a command that our default conversion gives otherwise."""
    ours, a = CommandConfig(), CommandConfig.authors()
    assert (
        to_pcmd((0.0, 0.0, 7.6 * YAW_PCT), CommandConfig(yaw_dead_zone=8, rounding="ceil"))[2] == 8
    )
    assert to_pcmd((0.0, 0.0, 7.6 * YAW_PCT), a)[2] == 0  # dead zone on the unrounded yaw
    assert to_pcmd((-0.003, 0.003, 0.0), ours).tolist() == [0, 0, 0]
    assert to_pcmd((-0.003, 0.003, 0.0), a).tolist() == [-1, -1, 0]  # small-velocity rule
    assert to_pcmd((3.0, 0.0, 0.0), ours).tolist() == [100, 0, 0]
    assert to_pcmd((3.0, 0.0, 0.0), a).tolist() == [150, 0, 0]  # no clamp


def _authors_scalar(v: tuple[float, float, float]) -> list[int]:
    """The authors' rule written per component with Python's math.ceil (an independent check of
    the vectorised conversion: signs of zero, band edges, order of dead zone and rounding)."""
    vx, vy, wz = v
    roll, pitch = math.ceil(100 * vx / 2), math.ceil(-100 * vy / 2)
    yaw = 100 * wz / math.radians(60)
    yaw = 0 if abs(yaw) < 8 else math.ceil(yaw)
    if 0.002 <= abs(vx) <= 0.005:
        roll = 1 if vx > 0 else -1
    if 0.002 <= abs(vy) <= 0.005:
        pitch = -1 if vy > 0 else 1
    return [roll, pitch, yaw]


@settings(max_examples=400, deadline=None)
@given(
    v=st.tuples(
        st.floats(-0.02, 0.02) | st.floats(-5.0, 5.0),
        st.floats(-0.02, 0.02) | st.floats(-5.0, 5.0),
        st.floats(-0.3, 0.3) | st.floats(-3.0, 3.0),
    )
)
def test_property_authors_conversion_matches_scalar_rule(v: tuple) -> None:
    assert to_pcmd(v, CommandConfig.authors()).tolist() == _authors_scalar(v)


def test_teacher_authors_config_is_the_authors_conversion() -> None:
    from hydra import compose, initialize_config_dir

    from nser.app.job import CONF_DIR
    from nser.flight.controllers import command_config

    with initialize_config_dir(str(CONF_DIR), version_base=None):
        c = compose("evaluate", ["controller=teacher_authors"])
    assert command_config(c.controller.commands) == CommandConfig.authors()
    assert c.controller.ibvs.depth_model == "constant"
