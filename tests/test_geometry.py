"""Oriented box, keypoint order and IoU: hand-computed cases and a rotating synthetic car."""

from __future__ import annotations

import math

import cv2
import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from nser.geometry.iou import bbox_iou, quad_iou
from nser.geometry.obb import (
    MIN_PART_PIXELS,
    PART_BACK,
    PART_FRONT,
    Keypoints,
    OrderRule,
    clockwise,
    keypoints_from_corners,
    keypoints_from_parts,
    largest_contour,
    mask_centroid,
    order_keypoints,
    oriented_box,
    shoelace,
)

CAR_L, CAR_W = 60.0, 30.0  # px, the synthetic car's length (front along +x of its frame), width
IMG = (200, 200)  # H, W
CENTRE = np.array([100.0, 100.0])
SUBPIXEL = 4  # cv2.fillPoly shift bits


def rot(theta: float) -> np.ndarray:
    """Rotation in image coordinates (y down): a positive angle turns clockwise on screen."""
    c, s = math.cos(theta), math.sin(theta)
    return np.array([[c, -s], [s, c]])


def true_corners(theta: float) -> np.ndarray:
    """The car's corners in the expected order [front_1, front_2, back_2, back_1].

    In the car frame (front +x, "y down" like the image) the loop (a,−b) → (a,b) → (−a,b) →
    (−a,−b) has shoelace +8ab > 0, i.e. clockwise on screen, and starts with the front edge; a
    proper rotation keeps both properties for every heading.
    """
    a, b = CAR_L / 2, CAR_W / 2
    local = np.array([[a, -b], [a, b], [-a, b], [-a, -b]])
    return local @ rot(theta).T + CENTRE


def fill(img: np.ndarray, poly: np.ndarray, value: int) -> None:
    pts = np.round(poly * (1 << SUBPIXEL)).astype(np.int32)
    cv2.fillPoly(img, [pts], int(value), lineType=cv2.LINE_8, shift=SUBPIXEL)


def car_part_map(theta: float) -> np.ndarray:
    corners = true_corners(theta)
    img = np.zeros(IMG, np.uint8)
    fill(img, corners, PART_BACK)
    mid_r, mid_l = (corners[1] + corners[2]) / 2, (corners[0] + corners[3]) / 2
    fill(img, np.array([corners[0], corners[1], mid_r, mid_l]), PART_FRONT)
    return img


# ---------------------------------------------------------------- box, contour, centroid


def test_oriented_box_of_axis_aligned_rectangle() -> None:
    m = np.zeros((50, 60), np.uint8)
    m[10:21, 5:36] = 1  # x 5..35, y 10..20 (pixel centres)
    box = oriented_box(m)
    assert box is not None and box.shape == (4, 2) and box.dtype == np.float64
    assert np.allclose(np.sort(box[:, 0]), [5, 5, 35, 35])
    assert np.allclose(np.sort(box[:, 1]), [10, 10, 20, 20])


def test_mask_centroid_uses_moments_not_contour_vertices() -> None:
    # An L shape: contour vertices are 6 corners, but the pixel mass sits in the long bar.
    m = np.zeros((40, 40), np.uint8)
    m[0:4, 0:40] = 1  # 160 px bar, centroid (19.5, 1.5)
    m[4:8, 0:4] = 1  # 16 px foot, centroid (1.5, 5.5)
    c = mask_centroid(m)
    expected = (160 * np.array([19.5, 1.5]) + 16 * np.array([1.5, 5.5])) / 176
    assert c is not None and np.allclose(c, expected)
    contour = largest_contour(m)
    assert not np.allclose(contour.reshape(-1, 2).mean(axis=0), expected, atol=1.0)


def test_empty_mask() -> None:
    m = np.zeros((10, 10), np.uint8)
    assert largest_contour(m) is None
    assert oriented_box(m) is None
    assert mask_centroid(m) is None
    assert keypoints_from_parts(m) is None


def test_one_pixel_mask() -> None:
    m = np.zeros((10, 10), np.uint8)
    m[3, 7] = PART_FRONT
    kp = keypoints_from_parts(m)
    assert kp is not None and kp.points.shape == (4, 2)
    assert np.allclose(kp.points, [7, 3])
    assert kp.rule == OrderRule.TOP_EDGE  # one front pixel is below MIN_PART_PIXELS
    assert np.allclose(mask_centroid(m), [7, 3])


def test_thin_line_mask() -> None:
    m = np.zeros((20, 40), np.uint8)
    m[5, 4:30] = PART_FRONT
    kp = keypoints_from_parts(m)
    assert kp is not None and np.all(np.isfinite(kp.points))
    assert np.allclose(np.sort(kp.points[:, 0]), [4, 4, 29, 29], atol=0.5)
    assert np.allclose(kp.points[:, 1], 5, atol=0.5)


def test_two_blobs_largest_wins() -> None:
    m = np.zeros((100, 100), np.uint8)
    m[5:10, 5:10] = PART_BACK  # 25 px speck
    m[40:80, 30:90] = PART_FRONT
    box = oriented_box(m > 0)
    assert np.allclose(np.sort(box[:, 0]), [30, 30, 89, 89])
    assert np.allclose(np.sort(box[:, 1]), [40, 40, 79, 79])
    # The speck is back-labelled with enough pixels, yet it is not part of the car's blob.
    assert 25 >= MIN_PART_PIXELS
    kp = keypoints_from_parts(m)
    # Had the speck counted, front and back would both exist ("parts"); the car's blob is all
    # front, whose centroid is the mask's: no direction, so the top edge decides.
    assert kp.rule == OrderRule.TOP_EDGE
    assert np.allclose(kp.points, [[30, 40], [89, 40], [89, 79], [30, 79]])


# ---------------------------------------------------------------- ordering


def test_car_seen_from_behind_order() -> None:
    """Front farther away = higher in the image: TL, TR, BR, BL."""
    corners = np.array([[10.0, 50.0], [10.0, 0.0], [40.0, 50.0], [40.0, 0.0]])  # shuffled
    front_c, back_c = np.array([25.0, 12.0]), np.array([25.0, 38.0])
    pts = order_keypoints(corners, front_c, back_c)
    assert np.array_equal(pts, [[10, 0], [40, 0], [40, 50], [10, 50]])
    assert shoelace(pts) > 0


def test_front_on_the_right_order() -> None:
    corners = np.array([[0.0, 0.0], [60.0, 0.0], [60.0, 30.0], [0.0, 30.0]])
    kp = keypoints_from_corners(corners, [45, 15], [15, 15])
    # Front edge x = 60; clockwise on screen along it goes top → bottom.
    assert np.array_equal(kp.points, [[60, 0], [60, 30], [0, 30], [0, 0]])
    assert kp.rule == OrderRule.PARTS


def test_fallback_rules() -> None:
    corners = np.array([[0.0, 0.0], [60.0, 0.0], [60.0, 30.0], [0.0, 30.0]])
    right_first = [[60, 0], [60, 30], [0, 30], [0, 0]]
    # Only the front part: the whole-mask centroid stands in for the back one.
    kp = keypoints_from_corners(corners, [45, 15], None, mask_c=[30, 15])
    assert kp.rule == OrderRule.ONE_PART and np.array_equal(kp.points, right_first)
    # Only the back part (on the left): front is the right edge again.
    kp = keypoints_from_corners(corners, None, [15, 15], mask_c=[30, 15])
    assert kp.rule == OrderRule.ONE_PART and np.array_equal(kp.points, right_first)
    # One part that *is* the whole mask gives no direction: falls through to `prev`.
    prev = np.array(right_first, float) + 1.0
    kp = keypoints_from_corners(corners, [30, 15], None, prev, mask_c=[30, 15])
    assert kp.rule == OrderRule.PREVIOUS and np.array_equal(kp.points, right_first)
    # Nothing: the top edge, left to right.
    kp = keypoints_from_corners(corners, None, None)
    assert kp.rule == OrderRule.TOP_EDGE
    assert np.array_equal(kp.points, [[0, 0], [60, 0], [60, 30], [0, 30]])
    assert kp.rule == "top_edge"  # the enum compares equal to its documented string


def test_part_maps_choose_rules() -> None:
    m = np.zeros((60, 100), np.uint8)
    m[10:40, 20:50] = PART_BACK
    m[10:40, 50:80] = PART_FRONT
    kp = keypoints_from_parts(m)
    assert isinstance(kp, Keypoints) and kp.rule == OrderRule.PARTS
    assert np.allclose(kp.points, [[79, 10], [79, 39], [20, 39], [20, 10]])
    m[m == PART_BACK] = 0
    m[10:40, 20:50] = PART_FRONT
    m[10:40, 76:80] = PART_BACK  # 120 px back sliver on the right: back is right, front left
    kp = keypoints_from_parts(m)
    assert kp.rule == OrderRule.PARTS
    assert np.allclose(kp.points, [[20, 39], [20, 10], [79, 10], [79, 39]])
    m[10:40, 76:80] = PART_FRONT
    m[10:13, 79] = PART_BACK  # 3 px: missing → one part whose centroid ≈ the mask's
    kp = keypoints_from_parts(m)
    assert kp.rule == OrderRule.TOP_EDGE  # front centroid within MIN_AXIS_PX of the mask's


@pytest.mark.parametrize("step_deg", [3.0])
def test_rotating_car_keypoints_track_true_corners(step_deg: float) -> None:
    """0..720° in 3° steps: every keypoint stays on its own true corner (no order flips)."""
    prev = None
    worst = 0.0
    for deg in np.arange(0.0, 720.0 + 1e-9, step_deg):
        theta = math.radians(deg)
        kp = keypoints_from_parts(car_part_map(theta), prev)
        assert kp is not None and kp.rule == OrderRule.PARTS, deg
        err = np.linalg.norm(kp.points - true_corners(theta), axis=1)
        worst = max(worst, float(err.max()))
        assert err.max() < 3.0, (deg, kp.points, true_corners(theta))
        assert shoelace(kp.points) > 0
        prev = kp.points
    print(f"rotating car: worst corner error {worst:.2f} px")


def test_rotating_car_with_a_missing_part_uses_previous() -> None:
    """With no parts at all, `prev` carries the order through a slow rotation."""
    prev = true_corners(0.0)
    for deg in np.arange(0.0, 360.0 + 1e-9, 3.0):
        theta = math.radians(deg)
        mask = (car_part_map(theta) > 0).astype(np.uint8)  # parts unknown: label 1 only
        corners = oriented_box(mask)
        kp = keypoints_from_corners(corners, None, None, prev)
        assert kp.rule == OrderRule.PREVIOUS
        assert np.linalg.norm(kp.points - true_corners(theta), axis=1).max() < 3.0, deg
        prev = kp.points


@settings(max_examples=200, deadline=None)
@given(
    cx=st.floats(-1e4, 1e4),
    cy=st.floats(-1e4, 1e4),
    w=st.floats(0.0, 500.0),
    h=st.floats(0.0, 500.0),
    theta=st.floats(-10.0, 10.0),
    fx=st.floats(-1.0, 1.0),
    fy=st.floats(-1.0, 1.0),
    perm=st.permutations(range(4)),
)
def test_order_is_a_clockwise_permutation(cx, cy, w, h, theta, fx, fy, perm) -> None:
    corners = np.array([[-w, -h], [w, -h], [w, h], [-w, h]]) / 2 @ rot(theta).T + [cx, cy]
    shuffled = corners[list(perm)]
    pts = order_keypoints(shuffled, [cx + fx * w, cy + fy * h], [cx, cy])
    assert pts.shape == (4, 2) and np.all(np.isfinite(pts))
    assert sorted(map(tuple, pts)) == sorted(map(tuple, shuffled))
    assert shoelace(pts) >= -1e-6 * max(1.0, w * h)


def test_clockwise_sort_has_positive_shoelace() -> None:
    pts = clockwise([[0, 0], [0, 10], [10, 10], [10, 0]])
    assert shoelace(pts) == pytest.approx(200.0)  # twice the area


# ---------------------------------------------------------------- IoU

SQUARE = np.array([[0.0, 0.0], [10.0, 0.0], [10.0, 10.0], [0.0, 10.0]])


def test_iou_identical_and_disjoint() -> None:
    assert quad_iou(SQUARE, SQUARE) == pytest.approx(1.0)
    assert bbox_iou(SQUARE, SQUARE) == pytest.approx(1.0)
    far = SQUARE + 100.0
    assert quad_iou(SQUARE, far) == 0.0
    assert bbox_iou(SQUARE, far) == 0.0


def test_iou_half_overlap() -> None:
    shifted = SQUARE + [5.0, 0.0]  # overlap 50, union 150
    assert quad_iou(SQUARE, shifted) == pytest.approx(1 / 3)
    assert bbox_iou(SQUARE, shifted) == pytest.approx(1 / 3)


def test_quad_iou_sees_rotation_bbox_iou_does_not() -> None:
    # A diamond inscribed in the square: area 50; bbox is the square itself.
    diamond = np.array([[5.0, 0.0], [10.0, 5.0], [5.0, 10.0], [0.0, 5.0]])
    assert quad_iou(SQUARE, diamond) == pytest.approx(0.5)
    assert bbox_iou(SQUARE, diamond) == pytest.approx(1.0)


def test_quad_iou_self_intersecting_order() -> None:
    bowtie = SQUARE[[0, 2, 1, 3]]
    assert quad_iou(SQUARE, bowtie) == pytest.approx(1.0)


@pytest.mark.parametrize(
    "bad",
    [
        np.zeros((4, 2)),
        np.array([[0.0, 0.0], [1.0, 0.0], [2.0, 0.0], [3.0, 0.0]]),
        np.full((4, 2), np.nan),
        np.array([[0.0, 0.0], [np.inf, 0.0], [1.0, 1.0], [0.0, 1.0]]),
    ],
)
def test_iou_degenerate_is_zero_not_nan(bad: np.ndarray) -> None:
    for fn in (quad_iou, bbox_iou):
        assert fn(bad, bad) == 0.0
        assert fn(bad, SQUARE) == 0.0


def test_quad_iou_collinear_diagonal_is_zero() -> None:
    line = np.array([[0.0, 0.0], [1.0, 1.0], [2.0, 2.0], [3.0, 3.0]])
    assert quad_iou(line, line) == 0.0
    assert bbox_iou(line, line) == 1.0  # its axis-aligned box is a 3×3 square
