"""Build a flight session from config: backend, perception, goal features, controller, monitor.
Shared by ``nser.fly`` and ``nser.evaluate`` (and its worker processes)."""

from __future__ import annotations

import logging
import math
from collections.abc import Mapping
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from nser.core.errors import ConfigError, check_choice
from nser.flight.controllers import TeacherController, goal_heading
from nser.flight.goal import GoalView, capture_goal, capture_goal_view, load_goal, load_goal_heading
from nser.flight.types import Controller
from nser.geometry.camera import Intrinsics
from nser.geometry.heading import wrap_angle
from nser.perception import build_perception
from nser.perception.base import Perception

log = logging.getLogger(__name__)

# what the twin's monitor measures the image error against: the controller's goal features, or
# the oracle's own (true arrival, whatever order the controller's perception gives the keypoints)
MONITOR_GOALS = ("controller", "truth")


@dataclass
class Session:
    backend: Any
    controller: Any
    goal: np.ndarray
    monitor: Any
    goal_source: str
    monitor_goal: np.ndarray | None = None  # flight.monitor_goal=truth: the oracle's goal features
    goal_heading: float | None = None  # the car's front heading (rad) in the backend's yaw frame


def build_backend(cfg: Mapping[str, Any]):
    name = str(cfg["backend"]["name"])
    check_choice("backend", name, ("twin", "olympe"))
    if name == "twin":
        from nser.flight.backends import TwinBackend

        return TwinBackend(cfg["sim"], cfg["camera"], cfg["drone"])
    from nser.flight.olympe_backend import OlympeBackend

    return OlympeBackend.from_config(cfg)


def _twin_goal(cfg: Mapping[str, Any], perception, gimbal: float) -> GoalView:
    """Goal features seen from the twin's goal pose (for a backend that cannot fly there)."""
    from nser.flight.backends import TwinBackend

    twin = TwinBackend(cfg["sim"], cfg["camera"], cfg["drone"])
    try:
        return capture_goal_view(twin, perception, gimbal)
    finally:
        twin.close()


def configured_heading(goal_cfg: Mapping[str, Any]) -> float | None:
    """``goal.heading_deg`` (the compass heading of the car's nose, clockwise like the drone's
    NED yaw) as the backends' yaw frame has it (rad, counter-clockwise), or None."""
    h = goal_cfg.get("heading_deg")
    if h is None:
        return None
    if isinstance(h, bool) or not isinstance(h, int | float) or not math.isfinite(h):
        raise ConfigError(f"goal.heading_deg must be a finite angle in degrees, got {h!r}.")
    return -math.radians(float(h))


def flight_heading(
    goal_front: float | None, nose: float | None, cfg: Mapping[str, Any], real: bool
) -> float | None:
    """The heading (rad, the backend's yaw frame) at which the flights hold the goal's front.

    ``goal_front``: where the goal's front points in the twin it was captured in (or a goal
    file's ``heading``); ``nose``: ``goal.heading_deg``, the car's nose in the backend's frame.
    In the twin the goal's own heading serves. A real drone's yaw is the compass's, so it takes
    ``nose``, turned by 180° when the goal capture named the car's tail its front (its front
    more than 90° from the twin car's nose, ``sim.car.yaw_deg``): the flights must name the same
    end as the goal. ``None`` when nothing gives a heading.
    """
    if nose is None:
        return None if real else goal_front
    if goal_front is None:
        return nose
    ref = math.radians(float((cfg.get("sim") or {}).get("car", {}).get("yaw_deg", 0.0)))
    if not real:
        ref = nose  # one frame: the configured nose against the goal's own front
    if abs(wrap_angle(goal_front - ref)) > math.pi / 2:
        log.warning(
            "the goal features name the car's tail its front (their front heads %.0f° from the "
            "car's nose); the flights name the same end, at goal.heading_deg + 180°",
            math.degrees(abs(wrap_angle(goal_front - ref))),
        )
        return wrap_angle(nose + math.pi)
    return nose


def build_controller(
    cfg: Mapping[str, Any],
    perception: Perception | None,
    intr: Intrinsics,
    goal: np.ndarray | None,
    altitude: float,
    gimbal_deg: float,
    heading: float | None = None,
) -> Controller:
    """The ``controller`` config's controller: the teacher over ``perception``, or the student."""
    name = str(cfg["name"])
    check_choice("controller", name, ("teacher", "student"))
    if name == "teacher":
        return TeacherController(perception, intr, goal, cfg, altitude, gimbal_deg, heading)
    from nser.flight.student_controller import StudentController

    return StudentController.from_config(cfg, intr, heading)


def _told_nose(perception: Perception | None, goal_cfg: Mapping[str, Any], real: bool):
    """The car's nose heading a splitter told the heading flies by (``goal.heading_deg``), or
    None: no told splitter, or the twin, whose frames carry their car's heading."""
    if not getattr(perception, "told", False):
        return None
    nose = configured_heading(goal_cfg)
    if real and nose is None:
        raise ConfigError(
            "the mask splitter is told the car's heading (model.context=told), and a real drone "
            "cannot see it: give goal.heading_deg (the compass heading of the car's nose, as the "
            "drone's yaw reads it), or fly a splitter trained with model.context=none."
        )
    return nose


def build_session(cfg: Mapping[str, Any]) -> Session:
    """``cfg`` is the resolved job config as a plain dict."""
    backend = build_backend(cfg)
    intr = backend.intr
    gimbal = float(cfg["flight"]["gimbal_deg"])
    is_teacher = str(cfg["controller"]["name"]) == "teacher"
    perception = build_perception(cfg["perception"], intr) if is_teacher else None
    goal_cfg = cfg.get("goal") or {}
    goal_file = goal_cfg.get("file")
    nose = _told_nose(perception, goal_cfg, backend.clock != "sim")
    heading = None
    if goal_file:
        goal, source = load_goal(Path(goal_file), intr), str(goal_file)
        heading = load_goal_heading(Path(goal_file))
    else:
        # capture from the twin's goal pose with the same perception (oracle for the student);
        # a real drone (wall clock) is never flown there: its goal view comes from the twin too
        cap = perception or build_perception({"name": "oracle"}, intr)
        if backend.clock == "sim":
            view, source = capture_goal_view(backend, cap, gimbal), "captured"
        else:
            view, source = _twin_goal(cfg, cap, gimbal), "captured in the twin"
        goal, heading = view.points, goal_heading(view.points, intr, view.yaw, gimbal)
        # logged here, once a flight (a randomised scene's label job captures many goals)
        if view.area_m2 is not None:
            log.info(
                "goal view: the car covers %.4f m² of ground (perception.footprint.area_m2)",
                view.area_m2,
            )
    heading = flight_heading(heading, configured_heading(goal_cfg), cfg, backend.clock != "sim")
    if nose is not None:  # the goal was seen in the twin (its car); the flights see this one
        perception.set_heading(nose)
    altitude = float(cfg["drone"]["altitude"])
    controller = build_controller(
        cfg["controller"], perception, intr, goal, altitude, gimbal, heading
    )
    monitor = monitor_goal = None
    if backend.clock == "sim":
        from nser.perception.oracle import OraclePerception

        monitor = OraclePerception(intr.width)
        which = str(cfg["flight"].get("monitor_goal", "controller"))
        check_choice("flight.monitor_goal", which, MONITOR_GOALS)
        if which == "truth" and perception is not None:
            monitor_goal = capture_goal(backend, monitor, gimbal)
    return Session(backend, controller, goal, monitor, source, monitor_goal, heading)
