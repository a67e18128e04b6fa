"""The paper's published figures that our tables are set beside (reference values, not ours).

Table 3 of the paper, simulation columns: per start pose and mean, the teacher (NSER-IBVS with
YOLO and the mask splitter) and the student, each flight distance (m) / time (s), the error norm
(px, 640 × 360) and the IoU over the last 3 s before landing. The paper gives no success rate
and no interval, and not how many runs each row averages beyond its 8 poses × 10 runs protocol.
"""

from __future__ import annotations

from nser.sim.poses import POSE_NAMES

_POSES = (*POSE_NAMES, "mean")  # the paper's rows: the 8 start poses, then their mean


def _rows(values: list[tuple[float, float, float, float]]) -> dict[str, dict[str, float]]:
    return {
        pose: {"distance_m": d, "time_s": t, "error_px": e, "iou": i}
        for pose, (d, t, e, i) in zip(_POSES, values, strict=True)
    }


# (distance m, time s, error px, IoU) per pose, in the order of _POSES, the last row the mean
PAPER_TABLE3_SIM: dict[str, dict[str, dict[str, float]]] = {
    "teacher": _rows(
        [
            (5.312, 23.466, 29.256, 0.530),
            (5.675, 24.226, 31.800, 0.503),
            (6.196, 27.315, 30.706, 0.517),
            (6.846, 32.358, 32.608, 0.488),
            (4.177, 20.228, 31.453, 0.519),
            (4.317, 19.637, 31.137, 0.494),
            (2.779, 15.988, 28.473, 0.518),
            (2.893, 13.667, 22.618, 0.606),
            (4.774, 22.111, 29.756, 0.522),
        ]
    ),
    "student": _rows(
        [
            (5.193, 24.164, 13.319, 0.759),
            (6.064, 28.298, 13.172, 0.766),
            (6.041, 27.917, 13.430, 0.758),
            (7.043, 35.535, 18.028, 0.718),
            (4.089, 20.481, 13.243, 0.762),
            (4.518, 21.987, 13.798, 0.759),
            (2.777, 14.900, 13.257, 0.763),
            (3.145, 17.035, 15.839, 0.728),
            (4.859, 23.790, 14.261, 0.752),
        ]
    ),
}

# Table 4 of the paper: the student is this many times faster than its teacher path (YOLO11n-seg,
# the mask splitter on the whole frame, IBVS) on the paper's GPU
PAPER_STUDENT_SPEEDUP = 11.0

PAPER_TABLE3_NOTE = (
    "Which definitions match the paper's: the error norm is the same (L2 norm of the 8 pixel "
    "differences of the 4 ordered corners, mean over the last 3 s before landing; equal in "
    "pixels at 640 × 360 only). The paper's IoU is that of the axis-aligned boxes of the goal "
    "and current points: our *IoU box* column; our *IoU quad* (of the two quadrilaterals) has no "
    "counterpart in the paper. Distance and time run from tracking start to landing in both "
    "(ours: first to last processed frame). Our error and IoU come from the twin's "
    "exact keypoints (the monitor) for every controller; the paper computed its student's "
    "metrics offline. The paper reports no success rate and "
    "no intervals; ours counts a success only for an arrival (goal rule and final error within "
    "the hard rule's 40 px)."
)

# Table 4 of the paper (per-frame latency, 640 × 360 real frames, 30 trials), our evaluator
# names as keys. The paper does not name its device (its setup is "a standard laptop"; the
# figures are read as GPU ones): compare ratios, not absolute times, with a CPU.
PAPER_TEACHER = "teacher_full"  # the benchmark evaluator that is the paper's teacher path
PAPER_TABLE4: dict[str, dict[str, float | str]] = {
    "teacher_full": {
        "label": "NSER IBVS",
        "avg_ms": 20.69,
        "std_ms": 7.63,
        "median_ms": 24.56,
        "min_ms": 6.45,
        "max_ms": 82.55,
        "fps": 48.30,
    },
    "student": {
        "label": "Student",
        "avg_ms": 1.85,
        "std_ms": 0.93,
        "median_ms": 1.84,
        "min_ms": 1.79,
        "max_ms": 235.64,
        "fps": 540.8,
    },
}
