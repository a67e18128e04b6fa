"""A real camera's calibration: OpenCV 3×3 K and distortion (k1 k2 p1 p2 k3) at a stated size.

The twin's own camera is an ideal square-pixel pinhole (:class:`nser.geometry.camera.Intrinsics`).
A user's camera is described by a calibration file instead; this module reads it, checks it and
maps pixels between the real (distorted, possibly anisotropic) image and the ideal pinhole image of
the same camera, whose focal length is ``fx`` and principal point ``(cx, cy)``. The IBVS law runs
in that ideal image: keypoints measured in a real frame go through :meth:`Calibration.undistort`.

Accepted files (the resolution the calibration was made at is part of it: K is meaningless
without it):

- plain text (``.txt``, like the authors' ``cam.txt``): three rows of three numbers (K), then
  optionally one row of 4 or 5 distortion coefficients; the resolution comes from the caller
  (``camera.calibration_size``) or from a comment line ``# size: WIDTH HEIGHT``;
- YAML or JSON: ``K`` / ``camera_matrix`` (3×3 nested list, 9 numbers, or ROS/OpenCV's
  ``{rows, cols, data}``), ``dist`` / ``distortion`` / ``distortion_coefficients`` (optional),
  ``width``/``height``, ``image_width``/``image_height`` (ROS ``camera_info``) or
  ``size: [W, H]``;
- OpenCV ``FileStorage`` YAML (first line ``%YAML:1.0``), read with ``cv2.FileStorage``.
"""

from __future__ import annotations

import json
import logging
import math
import re
from collections.abc import Mapping
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from nser.core.errors import ConfigError
from nser.geometry.camera import Intrinsics

_log = logging.getLogger(__name__)

DIST_NAMES = ("k1", "k2", "p1", "p2", "k3")
_K_KEYS = ("K", "k", "camera_matrix", "intrinsics", "intrinsic_matrix", "matrix")
_D_KEYS = ("dist", "distortion", "distortion_coefficients", "dist_coeffs", "D", "d")


@dataclass(frozen=True)
class Calibration:
    """Pinhole K (fx, fy, cx, cy; no skew) and OpenCV distortion at ``width × height`` pixels."""

    width: int
    height: int
    fx: float
    fy: float
    cx: float
    cy: float
    dist: tuple[float, float, float, float, float] = (0.0, 0.0, 0.0, 0.0, 0.0)
    source: str = ""

    def __post_init__(self) -> None:
        _validate(self)

    # -- views ----------------------------------------------------------------------------------
    @property
    def K(self) -> np.ndarray:  # noqa: N802 - the usual name
        return np.array([[self.fx, 0.0, self.cx], [0.0, self.fy, self.cy], [0.0, 0.0, 1.0]])

    @property
    def D(self) -> np.ndarray:  # noqa: N802 - OpenCV's name
        return np.asarray(self.dist, dtype=float)

    @property
    def has_distortion(self) -> bool:
        return any(abs(c) > 0.0 for c in self.dist)

    @property
    def is_ideal(self) -> bool:
        """No distortion and square pixels: the real image *is* the ideal pinhole image."""
        return not self.has_distortion and math.isclose(self.fx, self.fy, rel_tol=1e-9)

    def intrinsics(self) -> Intrinsics:
        """The ideal square-pixel pinhole of this camera (f = fx), in which IBVS works."""
        return Intrinsics(self.width, self.height, float(self.fx), float(self.cx), float(self.cy))

    def scaled(self, width: int, height: int) -> Calibration:
        """The same camera's calibration for frames resized to ``width × height``.

        Resizing scales fx, cx by width ratio and fy, cy by height ratio; distortion coefficients
        act on normalised coordinates and do not change.
        """
        if int(width) <= 0 or int(height) <= 0:
            raise ConfigError(f"cannot scale a calibration to {width}x{height} px.")
        sx, sy = int(width) / self.width, int(height) / self.height
        return Calibration(
            int(width),
            int(height),
            self.fx * sx,
            self.fy * sy,
            self.cx * sx,
            self.cy * sy,
            self.dist,
            self.source,
        )

    # -- pixel maps -----------------------------------------------------------------------------
    def undistort(self, uv: np.ndarray) -> np.ndarray:
        """Real-image pixels (N, 2) → pixels of the ideal pinhole (f = fx, same cx, cy)."""
        import cv2

        uv = np.asarray(uv, dtype=np.float64).reshape(-1, 2)
        out = np.full_like(uv, np.nan)
        ok = np.isfinite(uv).all(axis=1)
        if ok.any():
            xy = cv2.undistortPoints(
                uv[ok].reshape(-1, 1, 2),
                self.K,
                self.D,
                criteria=(cv2.TERM_CRITERIA_COUNT | cv2.TERM_CRITERIA_EPS, 50, 1e-10),
            ).reshape(-1, 2)
            out[ok] = xy * self.fx + np.array([self.cx, self.cy])
        return out

    def distort(self, uv_ideal: np.ndarray) -> np.ndarray:
        """Pixels of the ideal pinhole (N, 2) → real-image pixels (the inverse of :meth:`undistort`)."""
        uv = np.asarray(uv_ideal, dtype=np.float64).reshape(-1, 2)
        x = (uv[:, 0] - self.cx) / self.fx
        y = (uv[:, 1] - self.cy) / self.fx
        k1, k2, p1, p2, k3 = self.dist
        r2 = x * x + y * y
        radial = 1 + k1 * r2 + k2 * r2 * r2 + k3 * r2 * r2 * r2
        xd = x * radial + 2 * p1 * x * y + p2 * (r2 + 2 * x * x)
        yd = y * radial + p1 * (r2 + 2 * y * y) + 2 * p2 * x * y
        return np.stack([self.fx * xd + self.cx, self.fy * yd + self.cy], axis=1)

    def to_dict(self) -> dict[str, Any]:
        return {
            "width": self.width,
            "height": self.height,
            "K": self.K.tolist(),
            "dist": list(self.dist),
            "source": self.source,
        }


def _validate(c: Calibration) -> None:
    where = f"camera calibration {c.source}" if c.source else "camera calibration"
    if int(c.width) <= 0 or int(c.height) <= 0:
        raise ConfigError(
            f"{where}: the resolution {c.width}x{c.height} is not positive; state the size in "
            "pixels the calibration was made at (width/height keys, '# size: W H' in a text file, "
            "or camera.calibration_size=[W,H])."
        )
    vals = (c.fx, c.fy, c.cx, c.cy, *c.dist)
    if not all(math.isfinite(float(v)) for v in vals):
        raise ConfigError(f"{where}: K or the distortion holds a non-finite value ({vals}).")
    if c.fx <= 0 or c.fy <= 0:
        raise ConfigError(
            f"{where}: focal lengths fx={c.fx}, fy={c.fy} must be positive (K[0,0], K[1,1]); "
            "check that the file holds an OpenCV camera matrix."
        )
    if not (0 <= c.cx <= c.width and 0 <= c.cy <= c.height):
        raise ConfigError(
            f"{where}: the principal point ({c.cx}, {c.cy}) lies outside the {c.width}x{c.height} "
            "image; is the stated resolution the one the calibration was made at?"
        )


def _matrix(value: Any, where: str) -> np.ndarray:
    """A 3×3 K from a nested list, 9 numbers or an OpenCV/ROS ``{rows, cols, data}`` mapping."""
    if isinstance(value, dict) and "data" in value:
        value = value["data"]
    try:
        a = np.asarray(value, dtype=float)
    except (TypeError, ValueError) as exc:
        raise ConfigError(f"{where}: K is not numeric ({value!r}).") from exc
    if a.size == 9:
        a = a.reshape(3, 3)
    if a.shape != (3, 3):
        raise ConfigError(
            f"{where}: K must be a 3x3 matrix (OpenCV camera matrix), got shape {a.shape}."
        )
    return a


def _dist(value: Any, where: str) -> tuple[float, ...]:
    if value is None:
        return (0.0,) * 5
    if isinstance(value, dict) and "data" in value:
        value = value["data"]
    try:
        d = np.asarray(value, dtype=float).reshape(-1)
    except (TypeError, ValueError) as exc:
        raise ConfigError(f"{where}: the distortion is not numeric ({value!r}).") from exc
    if d.size not in (0, 4, 5):
        raise ConfigError(
            f"{where}: the distortion must hold 4 or 5 OpenCV coefficients (k1 k2 p1 p2 [k3]), "
            f"got {d.size}; rational/thin-prism models (8+ coefficients) are not supported."
        )
    return tuple(float(v) for v in np.pad(d, (0, 5 - d.size)))


def from_matrix(
    K: Any,  # noqa: N803
    width: int,
    height: int,
    dist: Any = None,
    source: str = "",
) -> Calibration:
    """Build and check a calibration from a 3×3 K (no skew, last row 0 0 1)."""
    where = f"camera calibration {source}" if source else "camera calibration"
    k = _matrix(K, where)
    if not np.isfinite(k).all():
        raise ConfigError(f"{where}: K holds a non-finite value:\n{k}")
    if not np.allclose(k[2], [0.0, 0.0, 1.0], atol=1e-6) or abs(k[1, 0]) > 1e-9:
        raise ConfigError(f"{where}: K must look like [[fx 0 cx] [0 fy cy] [0 0 1]]; got\n{k}")
    if abs(k[0, 1]) > 1e-6 * max(abs(k[0, 0]), 1.0):
        raise ConfigError(
            f"{where}: K has a skew K[0,1]={k[0, 1]}; skewed pixels are not supported."
        )
    return Calibration(
        int(width),
        int(height),
        float(k[0, 0]),
        float(k[1, 1]),
        float(k[0, 2]),
        float(k[1, 2]),
        _dist(dist, where),  # type: ignore[arg-type]
        source,
    )


def _first(d: dict, keys: tuple[str, ...]) -> Any:
    for k in keys:
        if k in d:
            return d[k]
    return None


def _size_of(d: dict, where: str) -> tuple[int, int] | None:
    for wk, hk in (("width", "height"), ("image_width", "image_height")):
        if wk in d and hk in d:
            return int(d[wk]), int(d[hk])
    for k in ("size", "resolution", "image_size"):
        if k in d:
            s = d[k]
            if isinstance(s, dict):
                s = (s.get("width"), s.get("height"))
            try:
                w, h = (int(v) for v in s)
            except (TypeError, ValueError) as exc:
                raise ConfigError(f"{where}: {k}={s!r} must be [width, height].") from exc
            return w, h
    return None


def _read_text(path: Path, where: str) -> tuple[Any, Any, tuple[int, int] | None]:
    rows, size = [], None
    for line in path.read_text(encoding="utf-8", errors="replace").splitlines():
        m = re.match(r"\s*#\s*(?:size|resolution)\s*[:=]?\s*(\d+)\s*[x, ]\s*(\d+)", line, re.I)
        if m:
            size = (int(m.group(1)), int(m.group(2)))
            continue
        line = line.split("#", 1)[0].strip()
        if not line:
            continue
        try:
            rows.append([float(t) for t in re.split(r"[,\s;]+", line.strip("[] ")) if t])
        except ValueError as exc:
            raise ConfigError(f"{where}: not a row of numbers: {line!r}.") from exc
    if len(rows) < 3 or any(len(r) != 3 for r in rows[:3]):
        raise ConfigError(
            f"{where}: a text calibration holds three rows of three numbers (K), then optionally "
            f"one row of 4 or 5 distortion coefficients; got rows of lengths {[len(r) for r in rows]}."
        )
    if len(rows) > 4:
        raise ConfigError(f"{where}: {len(rows)} rows; expected 3 (K) or 4 (K + distortion).")
    return rows[:3], (rows[3] if len(rows) == 4 else None), size


def _read_opencv_storage(path: Path, where: str) -> dict[str, Any]:
    import cv2

    fs = cv2.FileStorage(str(path), cv2.FILE_STORAGE_READ)
    try:
        out: dict[str, Any] = {}
        for key in (*_K_KEYS, *_D_KEYS):
            node = fs.getNode(key)
            if not node.empty():
                out[key] = node.mat() if node.isMap() or node.isSeq() else node.real()
        for key in ("image_width", "image_height", "width", "height"):
            node = fs.getNode(key)
            if not node.empty():
                out[key] = int(node.real())
        return out
    finally:
        fs.release()


def load_calibration(path: str | Path, size: tuple[int, int] | None = None) -> Calibration:
    """Read and check a calibration file (plain text, YAML, JSON or OpenCV FileStorage YAML).

    ``size`` (width, height) states the calibration's resolution where the file does not (a text
    file without a ``# size:`` line); where both give one they must agree.
    """
    p = Path(path).expanduser()
    where = f"camera.calibration={str(path)!r}"
    if not p.is_file():
        raise ConfigError(f"{where} does not exist; give the path of a calibration file.")
    suffix = p.suffix.lower()
    head = p.read_bytes()[:16]
    if head.startswith(b"%YAML"):
        d = _read_opencv_storage(p, where)
    elif suffix in (".txt", ".cam", ".calib", ""):
        k, dist, file_size = _read_text(p, where)
        d = {"K": k, "dist": dist}
        if file_size:
            d["width"], d["height"] = file_size
    elif suffix in (".yaml", ".yml", ".json"):
        try:
            if suffix == ".json":
                d = json.loads(p.read_text(encoding="utf-8"))
            else:
                import yaml

                d = yaml.safe_load(p.read_text(encoding="utf-8"))
        except Exception as exc:  # noqa: BLE001 - any parse error is the user's file
            raise ConfigError(f"{where} could not be parsed: {exc}") from exc
        if not isinstance(d, dict):
            raise ConfigError(f"{where}: expected a mapping with K (camera_matrix) and a size.")
    else:
        raise ConfigError(
            f"{where}: unknown calibration format {suffix!r}; use .txt, .yaml, .yml or .json."
        )
    K = _first(d, _K_KEYS)  # noqa: N806
    if K is None:
        raise ConfigError(f"{where}: no camera matrix (keys {list(_K_KEYS)}).")
    file_size = _size_of(d, where)
    if size is not None:
        size = (int(size[0]), int(size[1]))
        if file_size is not None and file_size != size:
            raise ConfigError(
                f"{where} states {file_size[0]}x{file_size[1]} px but camera.calibration_size="
                f"{list(size)}; drop one of them."
            )
    final = file_size or size
    if final is None:
        raise ConfigError(
            f"{where}: the calibration's resolution is not stated; add '# size: W H' to the text "
            "file, width/height keys to a YAML/JSON file, or set camera.calibration_size=[W,H]."
        )
    return from_matrix(K, final[0], final[1], _first(d, _D_KEYS), str(path))


def render_maps(
    cal: Calibration, max_grow: float = 1.6
) -> tuple[Intrinsics, np.ndarray, np.ndarray]:
    """How to render a calibrated camera: an ideal pinhole view, then one ``cv2.remap``.

    Returns the ideal pinhole to render (f = fx, its image grown so that it holds every ray the
    real image sees, at most ``max_grow`` times each side) and the remap grids (H, W) float32
    that give, for each real pixel, where to sample that ideal render.
    """
    w, h = cal.width, cal.height
    u, v = np.meshgrid(np.arange(w, dtype=np.float64) + 0.5, np.arange(h, dtype=np.float64) + 0.5)
    ideal = cal.undistort(np.stack([u.ravel(), v.ravel()], axis=1))
    grow = np.array([(max_grow - 1) / 2 * w, (max_grow - 1) / 2 * h])
    lo = np.maximum(np.floor(np.nanmin(ideal, axis=0)) - 1, -grow)
    hi = np.minimum(np.ceil(np.nanmax(ideal, axis=0)) + 1, np.array([w, h]) + grow)
    lo, hi = np.minimum(lo, 0.0), np.maximum(hi, [w, h])
    size = (hi - lo).astype(int)
    render = Intrinsics(int(size[0]), int(size[1]), cal.fx, cal.cx - lo[0], cal.cy - lo[1])
    mx = (ideal[:, 0] - lo[0] - 0.5).reshape(h, w).astype(np.float32)
    my = (ideal[:, 1] - lo[1] - 0.5).reshape(h, w).astype(np.float32)
    return render, np.nan_to_num(mx, nan=-1.0), np.nan_to_num(my, nan=-1.0)


def camera_intrinsics(camera: Mapping[str, Any]) -> Intrinsics:
    """The camera of the ``camera`` config: the Anafi's HFOV pinhole, or a calibration file.

    With ``camera.calibration`` the file's K (and distortion) is scaled to camera.width×height;
    the result is the ideal pinhole (f = fx) carrying the lens when frames are not that pinhole.
    """
    w, h = int(camera["width"]), int(camera["height"])
    if w < 16 or h < 16:
        raise ConfigError(f"camera.width/height={w}x{h} is too small (min 16).")
    path = camera.get("calibration")
    if not path:
        return Intrinsics.from_hfov(w, h, float(camera["hfov_deg"]))
    size = camera.get("calibration_size")
    cal = load_calibration(str(path), None if size is None else (int(size[0]), int(size[1])))
    cal_aspect, aspect = cal.width / cal.height, w / h
    if abs(cal_aspect / aspect - 1) > 0.02:
        _log.warning(
            "camera.calibration is for %dx%d px but frames are %dx%d: the aspect ratio changes, "
            "so the frames are the calibrated image stretched",
            cal.width,
            cal.height,
            w,
            h,
        )
    return Intrinsics.from_calibration(cal.scaled(w, h))
