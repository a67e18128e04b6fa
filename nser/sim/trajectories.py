"""Scripted and randomised perception flights around the car.

A flight is a list of waypoints (x, y, yaw) that a proportional pose follower turns into PCMD
commands for the kinematic drone, so recorded data has the motion of real flights. Waypoints keep
the car near the view: the drone sits roughly where the optical axis meets the car's distance for
its gimbal pitch (h / tan θ), heading at the car with a random offset.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

from nser.core.errors import check_choice

TRAJECTORIES = ("random", "orbit", "mixed", "envelope")


@dataclass(frozen=True)
class Waypoint:
    x: float
    y: float
    yaw: float


def _look_distance(altitude: float, gimbal_deg: float) -> float:
    return altitude / math.tan(math.radians(min(gimbal_deg, 89.0)))


def random_waypoints(
    rng: np.random.Generator, n: int, altitude: float, gimbal_deg: float, max_radius: float = 2.3
) -> list[Waypoint]:
    """``n`` random viewpoints around the car at the gimbal's look distance."""
    r0 = _look_distance(altitude, gimbal_deg)
    out = []
    for _ in range(n):
        phi = rng.uniform(-math.pi, math.pi)
        if gimbal_deg >= 80:
            r = rng.uniform(0.0, 0.45)
            yaw = rng.uniform(-math.pi, math.pi)
        else:
            r = float(np.clip(r0 * rng.uniform(0.65, 1.45), 0.35, max_radius))
            yaw = phi + math.pi + math.radians(rng.uniform(-22, 22))
        out.append(
            Waypoint(r * math.cos(phi), r * math.sin(phi), math.atan2(math.sin(yaw), math.cos(yaw)))
        )
    return out


def orbit_waypoints(
    rng: np.random.Generator, n: int, altitude: float, gimbal_deg: float, max_radius: float = 2.3
) -> list[Waypoint]:
    """An orbit round the car at a random radius and direction, facing it."""
    r = float(
        np.clip(_look_distance(altitude, gimbal_deg) * rng.uniform(0.8, 1.25), 0.3, max_radius)
    )
    phi0 = rng.uniform(-math.pi, math.pi)
    direction = rng.choice([-1.0, 1.0])
    span = rng.uniform(math.pi, 2 * math.pi)
    out = []
    for k in range(n):
        phi = phi0 + direction * span * k / max(n - 1, 1)
        yaw = phi + math.pi + math.radians(rng.uniform(-8, 8))
        out.append(
            Waypoint(r * math.cos(phi), r * math.sin(phi), math.atan2(math.sin(yaw), math.cos(yaw)))
        )
    return out


def approach_waypoints(
    rng: np.random.Generator,
    n: int,
    starts: Sequence[tuple[float, float, float]],
    goal: tuple[float, float, float],
    max_radius: float = 2.3,
) -> list[Waypoint]:
    """From a jittered flight start pose round the car to the goal pose, facing the car: the
    views the teacher and the student meet in flight (e.g. the far, small car of the up poses).

    Radius and bearing are interpolated (the short way round), with noise, so the path orbits
    the car as the teacher's flights do instead of crossing it."""
    sx, sy, syaw = starts[int(rng.integers(len(starts)))]
    sx, sy = sx + rng.normal(0, 0.15), sy + rng.normal(0, 0.15)
    r0, p0 = math.hypot(sx, sy), math.atan2(sy, sx)
    r1, p1 = math.hypot(goal[0], goal[1]), math.atan2(goal[1], goal[0])
    dp = math.atan2(math.sin(p1 - p0), math.cos(p1 - p0))
    off0 = math.atan2(math.sin(syaw - (p0 + math.pi)), math.cos(syaw - (p0 + math.pi)))
    out = []
    for k in range(n):
        t = k / max(n - 1, 1)
        phi = p0 + t * dp + (rng.normal(0, 0.12) if 0 < k < n - 1 else 0.0)
        r = float(np.clip(r0 + t * (r1 - r0) + rng.normal(0, 0.1), 0.35, max_radius))
        yaw = phi + math.pi + (1 - t) * off0 + math.radians(rng.uniform(-10, 10))
        out.append(
            Waypoint(r * math.cos(phi), r * math.sin(phi), math.atan2(math.sin(yaw), math.cos(yaw)))
        )
    return out


def make_waypoints(
    kind: str,
    rng: np.random.Generator,
    n: int,
    altitude: float,
    gimbal_deg: float,
    starts: Sequence[tuple[float, float, float]] = (),
    goal: tuple[float, float, float] | None = None,
) -> list[Waypoint]:
    """Waypoints of one perception flight: ``random`` viewpoints, an ``orbit``, ``mixed`` (one of
    the two), or ``envelope``: one of orbit / random / an approach from one of the flight start
    poses ``starts`` to the ``goal`` (:func:`approach_waypoints`), each a third of the runs."""
    check_choice("generate.trajectory", kind, TRAJECTORIES)
    if kind == "envelope":
        if not starts or goal is None:
            raise ValueError("trajectory 'envelope' needs the flight start poses and the goal")
        kind = ("orbit", "random", "approach")[int(rng.integers(3))]
        if kind == "approach":
            return approach_waypoints(rng, n, starts, goal)
    if kind == "mixed":
        kind = "orbit" if rng.random() < 0.5 else "random"
    return (orbit_waypoints if kind == "orbit" else random_waypoints)(rng, n, altitude, gimbal_deg)


def follow(
    state_xy_yaw: tuple[float, float, float],
    wp: Waypoint,
    gain: float = 60.0,
    yaw_gain: float = 80.0,
    cap: float = 35.0,
) -> np.ndarray:
    """PCMD (roll, pitch, yaw) that steers the drone toward a waypoint (P control, capped)."""
    x, y, yaw = state_xy_yaw
    ex, ey = wp.x - x, wp.y - y
    c, s = math.cos(yaw), math.sin(yaw)
    e_fwd, e_right = ex * c + ey * s, ex * s - ey * c
    e_yaw = math.atan2(math.sin(wp.yaw - yaw), math.cos(wp.yaw - yaw))
    cmd = np.array([gain * e_right, gain * e_fwd, -yaw_gain * e_yaw])  # yaw + = clockwise
    return np.clip(np.round(cmd), -cap, cap)


def reached(
    state_xy_yaw: tuple[float, float, float],
    wp: Waypoint,
    tol_m: float = 0.08,
    tol_deg: float = 6.0,
) -> bool:
    x, y, yaw = state_xy_yaw
    e_yaw = math.degrees(abs(math.atan2(math.sin(wp.yaw - yaw), math.cos(wp.yaw - yaw))))
    return math.hypot(wp.x - x, wp.y - y) < tol_m and e_yaw < tol_deg
