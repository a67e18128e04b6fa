"""A gymnasium environment over the twin, so the twin is usable on its own.

``reset(seed=..., options={"pose": "left"})`` places the drone at a (jittered) start pose;
``step(action)`` holds the PCMD action (roll, pitch, yaw percentages) for one control period and
returns the next observation. Observations are a dict: ``rgb`` (when rendered), ``part`` (the
ground-truth part map, 0/1/2) and ``pose`` (x, y, z, yaw). The reward is the negative distance
to the goal pose (ground truth of the twin); episodes end by truncation at ``max_steps`` (the
paper's termination rules live in the flight runner, which works with any backend). The drone,
its start poses, drawn response and goal distance are :class:`~nser.sim.twin_drone.TwinDrone`'s,
the same as the flight loop's twin backend.

Registered with gymnasium as ``nser/Twin-v0`` when this module is imported:
``import nser.sim.env; gymnasium.make("nser/Twin-v0", render_size=(160, 90))`` (or, without the
import, ``gymnasium.make("nser.sim.env:nser/Twin-v0")``). Left out, ``sim``/``camera``/``drone``
are the package's default configs (``conf/sim/twin.yaml``, ``camera/anafi.yaml``,
``drone/anafi.yaml``).
"""

from __future__ import annotations

from collections.abc import Mapping
from typing import Any

import gymnasium as gym
import numpy as np
from gymnasium import spaces

from nser.sim.drone import DroneParams, KinematicDrone
from nser.sim.poses import POSE_NAMES, Pose2D
from nser.sim.twin import Frame, Twin
from nser.sim.twin_drone import TwinDrone

CONTROL_DT = 0.15  # s: each command lasts 0.15 s in the paper's loop
ENV_ID = "nser/Twin-v0"


def default_config(group: str, name: str) -> dict[str, Any]:
    """A config file of the package (``conf/<group>/<name>.yaml``), resolved, as a dict."""
    from omegaconf import OmegaConf

    from nser.core.paths import CONF_DIR

    path = f"{CONF_DIR}/{group}/{name}.yaml"
    return OmegaConf.to_container(OmegaConf.load(path), resolve=True)  # type: ignore[return-value]


class TwinEnv(gym.Env):
    """Closed-loop drone-in-the-twin environment (one pybullet client per instance)."""

    metadata = {"render_modes": ["rgb_array"], "render_fps": 15}

    def __init__(
        self,
        sim: Mapping[str, Any] | None = None,
        camera: Mapping[str, Any] | None = None,
        drone: Mapping[str, Any] | None = None,
        render_rgb: bool = True,
        control_dt: float = CONTROL_DT,
        max_steps: int = 500,
        render_mode: str | None = None,
        render_size: tuple[int, int] | None = None,
    ) -> None:
        """``render_size=(width, height)`` replaces the camera's image size (the field of view
        stays); ``render_mode="rgb_array"``: :meth:`render` returns the last colour frame."""
        if render_mode not in (None, *self.metadata["render_modes"]):
            raise ValueError(
                f"render_mode={render_mode!r}; choose one of {self.metadata['render_modes']}"
            )
        self.render_mode = render_mode
        sim = sim if sim is not None else default_config("sim", "twin")
        camera = dict(camera if camera is not None else default_config("camera", "anafi"))
        drone = drone if drone is not None else default_config("drone", "anafi")
        if render_size is not None:
            camera["width"], camera["height"] = (int(v) for v in render_size)
        self.body: TwinDrone | None = TwinDrone(sim, camera, drone)
        self.render_rgb = render_rgb
        self.control_dt = float(control_dt)
        self.max_steps = int(max_steps)
        h, w = self.body.intr.height, self.body.intr.width
        obs = {
            "part": spaces.Box(0, 2, (h, w), np.uint8),
            "pose": spaces.Box(-np.inf, np.inf, (4,), np.float64),
        }
        if render_rgb:
            obs["rgb"] = spaces.Box(0, 255, (h, w, 3), np.uint8)
        self.observation_space = spaces.Dict(obs)
        self.action_space = spaces.Box(-100, 100, (3,), np.int64)
        self._steps = 0

    # the episode's drone and what it sees: the TwinDrone's (None once closed)
    @property
    def twin(self) -> Twin | None:
        return None if self.body is None else self.body.twin

    @property
    def intrinsics(self):
        return self.body.intr

    @property
    def sim_cfg(self) -> Mapping[str, Any]:
        return self.body.sim_cfg

    @property
    def params(self) -> DroneParams:
        return self.body.params

    @property
    def goal(self) -> Pose2D:
        return self.body.goal

    @property
    def drone(self) -> KinematicDrone | None:
        return None if self.body is None else self.body.drone

    @property
    def dynamics(self) -> dict[str, Any]:
        """The episode's drawn drone (``drone.randomize``)."""
        return self.body.dynamics

    @property
    def frame(self) -> Frame | None:
        return None if self.body is None else self.body.frame

    def _observe(self) -> dict[str, np.ndarray]:
        s = self.drone.s
        frame = self.body.render(self.render_rgb)
        obs = {"part": frame.part, "pose": np.array([s.x, s.y, s.z, s.yaw])}
        if self.render_rgb:
            obs["rgb"] = frame.rgb
        return obs

    def _info(self) -> dict[str, Any]:
        s = self.drone.s
        goal_m, yaw_deg = self.body.goal_distance()
        return {
            "t": s.t,
            "distance_m": self.drone.distance,
            "goal_distance_m": goal_m,
            "goal_yaw_error_deg": yaw_deg,
        }

    def reset(self, *, seed: int | None = None, options: dict | None = None):
        super().reset(seed=seed)
        options = options or {}
        name = options.get("pose", POSE_NAMES[0])
        pose = self.body.pose_of(name, self.np_random, jittered=options.get("jitter", True))
        if "gimbal_deg" in options:
            self.twin.set_gimbal(float(options["gimbal_deg"]))
        # the episode's drone (drone.randomize) and its noise, from the episode's seed
        self.body.place(pose, int(self.np_random.integers(0, 2**31 - 1)))
        self._steps = 0
        return self._observe(), self._info()

    def step(self, action):
        if self.drone is None:
            raise RuntimeError("call reset() before step()")
        self.drone.step(np.asarray(action), self.control_dt)
        self._steps += 1
        obs = self._observe()
        info = self._info()
        return obs, -info["goal_distance_m"], False, self._steps >= self.max_steps, info

    def render(self):
        return None if self.frame is None else self.frame.rgb

    def close(self) -> None:
        if self.body is not None:  # twice is fine (gymnasium's checker closes again)
            self.body.close()
            self.body = None


def register_env() -> None:
    """``gymnasium.make("nser/Twin-v0", **kwargs)`` builds :class:`TwinEnv` (idempotent)."""
    if ENV_ID not in gym.registry:
        gym.register(id=ENV_ID, entry_point="nser.sim.env:TwinEnv")


register_env()
