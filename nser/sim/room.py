"""Analytic renderer of the test room: floor (with the carpet) and four walls are planes, and the
image of a plane is a homography of its texture, so each surface is one ``cv2.warpPerspective``
of a pre-shaded texture atlas.

Exact for planes and several times cheaper than rasterising a full-screen textured floor with
pybullet's TinyRenderer (several times faster; docs/results.md). Diffuse shading
from the ceiling light and the car's soft contact shadow do not depend on the viewpoint, so they
are baked into the atlases once. Objects (car, distractors) are rendered by pybullet and drawn
over the room: they stand inside it, so they are always nearer than the room surfaces.
"""

from __future__ import annotations

from dataclasses import dataclass

import cv2
import numpy as np

from nser.geometry.camera import Intrinsics


@dataclass(frozen=True)
class RoomGeometry:
    """Room extents in metres, centred on the car (carpet centred too)."""

    carpet_size: tuple[float, float] = (5.0, 4.0)
    room_size: tuple[float, float] = (9.0, 8.0)
    room_height: float = 3.0


@dataclass(frozen=True)
class Lighting:
    """Diffuse shading: ambient + a ceiling point light (Lambert, soft inverse-square falloff)."""

    ambient: float = 0.55
    diffuse: float = 0.55
    light_pos: tuple[float, float, float] = (0.3, -0.4, 2.8)
    tint: tuple[float, float, float] = (1.0, 1.0, 1.0)
    shadow_strength: float = 0.0  # soft contact shadow of the car on the floor; 0 disables
    shadow_spread: float = 0.08  # m


@dataclass(frozen=True)
class _Surface:
    """A textured rectangle: world point of atlas pixel (0, 0), world axes of columns and rows."""

    atlas: np.ndarray  # (h, w, 4) uint8 RGBA, alpha 255 inside the surface
    origin: np.ndarray
    e_col: np.ndarray  # world step per atlas column
    e_row: np.ndarray  # world step per atlas row
    normal: np.ndarray  # facing into the room


def _tile(tex: np.ndarray, h: int, w: int) -> np.ndarray:
    reps = (-(-h // tex.shape[0]), -(-w // tex.shape[1]), 1)
    return np.tile(tex, reps)[:h, :w]


def _shade(points: np.ndarray, normal: np.ndarray, light: Lighting) -> np.ndarray:
    to_light = np.asarray(light.light_pos, np.float32) - points
    dist2 = np.maximum((to_light**2).sum(-1), 1e-6)
    lam = np.clip((to_light @ normal) / np.sqrt(dist2), 0, 1) * (6.0 / (dist2 + 2.0))
    return light.ambient + light.diffuse * lam


class RoomRenderer:
    """Renders the room for one camera resolution; atlases are built once per twin."""

    def __init__(
        self,
        geometry: RoomGeometry,
        carpet: np.ndarray,
        floor: np.ndarray,
        wall: np.ndarray,
        lighting: Lighting,
        pixels_per_m: float,
        shadow_box: tuple[tuple[float, float], float, float] | None = None,
        interpolation: int = cv2.INTER_LINEAR,
    ) -> None:
        self.geo = geometry
        self.interp = interpolation
        self.ppm = float(pixels_per_m)
        hx, hy = geometry.room_size[0] / 2, geometry.room_size[1] / 2
        hz = geometry.room_height
        s = 1.0 / self.ppm
        # floor atlas: columns along +x, rows along -y (so the image is not mirrored)
        fw, fh = int(round(2 * hx * self.ppm)), int(round(2 * hy * self.ppm))
        img = _tile(floor, fh, fw).astype(np.float32)
        cw = carpet.shape[1]
        cx0 = int(round((hx - geometry.carpet_size[0] / 2) * self.ppm))
        cy0 = int(round((hy - geometry.carpet_size[1] / 2) * self.ppm))
        carpet_px = cv2.resize(
            carpet,
            (
                int(round(geometry.carpet_size[0] * self.ppm)),
                int(round(geometry.carpet_size[1] * self.ppm)),
            ),
            interpolation=cv2.INTER_AREA
            if cw > geometry.carpet_size[0] * self.ppm
            else cv2.INTER_LINEAR,
        )
        img[cy0 : cy0 + carpet_px.shape[0], cx0 : cx0 + carpet_px.shape[1]] = carpet_px
        cols, rows = np.meshgrid((np.arange(fw) + 0.5) * s - hx, hy - (np.arange(fh) + 0.5) * s)
        pts = np.stack([cols, rows, np.zeros_like(cols)], -1).astype(np.float32)
        shade = _shade(pts, np.array([0, 0, 1], np.float32), lighting)
        if shadow_box is not None and lighting.shadow_strength > 0:
            (sx, sy), hl, hw = shadow_box
            dx = np.maximum(np.abs(cols - sx) - hl, 0)
            dy = np.maximum(np.abs(rows - sy) - hw, 0)
            shade *= 1 - lighting.shadow_strength * np.exp(
                -((dx**2 + dy**2) / lighting.shadow_spread**2)
            )
        self.surfaces = [
            self._surface(
                img,
                shade,
                lighting,
                np.array([-hx, hy, 0.0]),
                np.array([s, 0, 0]),
                np.array([0, -s, 0]),
                np.array([0, 0, 1.0]),
            )
        ]
        # walls: columns along the wall, rows downward from the top edge
        wh = int(round(hz * self.ppm))
        for origin, e_col, length, normal in (
            (np.array([hx, -hy, hz]), np.array([0, s, 0]), 2 * hy, np.array([-1.0, 0, 0])),
            (np.array([-hx, hy, hz]), np.array([0, -s, 0]), 2 * hy, np.array([1.0, 0, 0])),
            (np.array([hx, hy, hz]), np.array([-s, 0, 0]), 2 * hx, np.array([0, -1.0, 0])),
            (np.array([-hx, -hy, hz]), np.array([s, 0, 0]), 2 * hx, np.array([0, 1.0, 0])),
        ):
            ww = int(round(length * self.ppm))
            wimg = _tile(wall, wh, ww).astype(np.float32)
            skirting = int(round(0.12 * self.ppm))
            wimg[wh - skirting :] *= 0.45
            c, r = np.meshgrid(np.arange(ww) + 0.5, np.arange(wh) + 0.5)
            wpts = (
                origin[None, None] + c[..., None] * e_col + r[..., None] * np.array([0, 0, -s])
            ).astype(np.float32)
            self.surfaces.append(
                self._surface(
                    wimg,
                    _shade(wpts, normal.astype(np.float32), lighting),
                    lighting,
                    origin,
                    e_col,
                    np.array([0, 0, -s]),
                    normal,
                )
            )

    @staticmethod
    def _surface(
        img: np.ndarray, shade: np.ndarray, light: Lighting, origin, e_col, e_row, normal
    ) -> _Surface:
        rgb = np.clip(img * shade[..., None] * np.asarray(light.tint, np.float32), 0, 255).astype(
            np.uint8
        )
        atlas = np.concatenate([rgb, np.full(rgb.shape[:2] + (1,), 255, np.uint8)], axis=2)
        return _Surface(
            atlas,
            origin.astype(float),
            e_col.astype(float),
            e_row.astype(float),
            normal.astype(float),
        )

    def render(self, intr: Intrinsics, cam_pos: np.ndarray, R_wc: np.ndarray) -> np.ndarray:  # noqa: N803
        """Colour (H, W, 3) uint8 of the room seen by a camera at ``cam_pos`` with ``R_wc``."""
        W, H = intr.width, intr.height  # noqa: N806
        K, Rt = intr.K, R_wc.T  # noqa: N806
        out = np.zeros((H, W, 3), np.uint8)
        filled = np.zeros((H, W), bool)
        # ray direction in world, linear in the pixel (u, v): d = Rt.T @ Kinv @ [u, v, 1]
        Kinv = np.linalg.inv(K)  # noqa: N806
        A = R_wc @ Kinv  # noqa: N806
        u = np.arange(W, dtype=np.float32) + 0.5
        v = np.arange(H, dtype=np.float32) + 0.5
        for surf in self.surfaces:
            n_dot = A.T @ surf.normal  # d·n as a linear function of (u, v, 1)
            facing = n_dot[0] * u[None, :] + n_dot[1] * v[:, None] + n_dot[2] < -1e-9
            todo = facing & ~filled
            if not todo.any():
                continue
            Hm = K @ Rt @ np.stack([surf.e_col, surf.e_row, surf.origin - cam_pos], axis=1)  # noqa: N806
            # pixel centres: atlas (c, r) centre is at c + 0.5; image pixel centres at u + 0.5
            shift = np.array([[1, 0, -0.5], [0, 1, -0.5], [0, 0, 1.0]])
            Hm = shift @ Hm @ np.linalg.inv(shift)  # noqa: N806
            warped = cv2.warpPerspective(
                surf.atlas,
                Hm,
                (W, H),
                flags=self.interp,
                borderMode=cv2.BORDER_CONSTANT,
                borderValue=(0, 0, 0, 0),
            )
            take = todo & (warped[..., 3] > 0)
            out[take] = warped[..., :3][take]
            filled |= take
            if filled.all():
                break
        return out
