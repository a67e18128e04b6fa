"""The user's own target car from a mesh file, made ready for pybullet.

pybullet reads Wavefront OBJ with one diffuse texture per shape. A user's car comes as OBJ (+MTL
and textures), GLB/GLTF (embedded textures, PBR colours), STL or PLY (no or per-vertex colour).
We load it with trimesh, turn it so its declared front is +x and its up is +z, scale it to the
real car's length, bake every material colour and texture into one texture atlas and write an OBJ
(+MTL+PNG) into a cache folder keyed by the file's content and these settings. The cache folder
is built under a temporary name and renamed, so a half-written mesh is never loaded.

FBX is not read: convert it first with ``assimp export car.fbx car.glb`` (Debian package
``assimp-utils``).
"""

from __future__ import annotations

import hashlib
import json
import os
import shutil
import tempfile
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

import numpy as np

from nser.core.errors import ConfigError

AXES: dict[str, tuple[float, float, float]] = {
    "+x": (1.0, 0.0, 0.0),
    "-x": (-1.0, 0.0, 0.0),
    "+y": (0.0, 1.0, 0.0),
    "-y": (0.0, -1.0, 0.0),
    "+z": (0.0, 0.0, 1.0),
    "-z": (0.0, 0.0, -1.0),
}
MESH_FORMATS = (".obj", ".glb", ".gltf", ".stl", ".ply", ".off")
CACHE_VERSION = 1  # bump when the conversion changes: old cache entries are then ignored
OBJ_NAME = "target.obj"


def axis_vector(key: str, value: Any) -> np.ndarray:
    """The unit vector of an axis name ('+x', '-y', ...; 'x' means '+x')."""
    name = str(value).strip().lower()
    if name in ("x", "y", "z"):
        name = "+" + name
    if name not in AXES:
        raise ConfigError(f"{key}={value!r} is not an axis; choose one of {list(AXES)}.")
    return np.asarray(AXES[name])


def align_rotation(front: np.ndarray, up: np.ndarray) -> np.ndarray:
    """Rotation R (3×3, det +1) with R·front = +x and R·up = +z (the twin's car frame)."""
    f = np.asarray(front, float)
    u = np.asarray(up, float)
    if abs(float(f @ u)) > 1e-9:
        raise ConfigError(
            f"sim.target.front_axis and sim.target.up_axis must be perpendicular; got {f} and {u}."
        )
    left = np.cross(u, f)
    return np.stack([f, left, u])


def car_transform(
    bounds: np.ndarray, front: np.ndarray, up: np.ndarray, length_m: float
) -> np.ndarray:
    """4×4 transform of mesh coordinates into the car frame (front +x, up +z, metres).

    The scale makes the mesh's extent along its front axis ``length_m``; the result has its
    footprint centred on the origin and its lowest point at z = 0.
    """
    R = align_rotation(front, up)  # noqa: N806
    lo, hi = np.asarray(bounds[0], float), np.asarray(bounds[1], float)
    extent = float(np.abs(front) @ (hi - lo))
    if not np.isfinite(extent) or extent <= 1e-12:
        raise ConfigError(
            f"the target mesh has zero extent along its front axis {front.tolist()} "
            f"(bounds {lo.tolist()} .. {hi.tolist()}); check sim.target.front_axis and the file."
        )
    scale = float(length_m) / extent
    corners = np.array(
        [[x, y, z] for x in (lo[0], hi[0]) for y in (lo[1], hi[1]) for z in (lo[2], hi[2])]
    )
    c = corners @ R.T * scale
    cmin, cmax = c.min(0), c.max(0)
    shift = np.array([-(cmin[0] + cmax[0]) / 2, -(cmin[1] + cmax[1]) / 2, -cmin[2]])
    T = np.eye(4)  # noqa: N806
    T[:3, :3] = R * scale
    T[:3, 3] = shift
    return T


def _file_key(path: Path) -> str:
    """Content hash of the mesh and of the material/texture files beside it."""
    h = hashlib.sha256(path.read_bytes())
    for p in sorted(path.parent.iterdir()):
        if p != path and p.suffix.lower() in (
            ".mtl",
            ".png",
            ".jpg",
            ".jpeg",
            ".bmp",
            ".tga",
            ".bin",
        ):
            st = p.stat()
            h.update(f"{p.name}:{st.st_size}:{st.st_mtime_ns}".encode())
    return h.hexdigest()[:16]


def _to_texture(geom: Any, color: Sequence[int]) -> Any:
    """Give a trimesh geometry a texture (uv + image): colours become a small colour atlas."""
    import trimesh
    from trimesh.visual import ColorVisuals, TextureVisuals

    v = geom.visual
    if isinstance(v, TextureVisuals):
        mat = v.material
        img = getattr(mat, "image", None)
        if img is None:
            img = getattr(mat, "baseColorTexture", None)
        if v.uv is not None and img is not None and len(v.uv) == len(geom.vertices):
            if not isinstance(mat, trimesh.visual.material.SimpleMaterial):
                v.material = mat.to_simple()
            return geom
        main = np.asarray(getattr(mat, "main_color", color), dtype=np.uint8)
        geom.visual = ColorVisuals(geom, face_colors=np.tile(main, (len(geom.faces), 1)))
    elif getattr(v, "kind", None) is None:
        geom.visual = ColorVisuals(geom, face_colors=np.tile(color, (len(geom.faces), 1)))
    geom.visual = geom.visual.to_texture()
    return geom


def _load(path: Path, key: str) -> Any:
    """All triangles of the file as one trimesh.Trimesh in the file's frame (textures kept)."""
    import trimesh

    try:
        loaded = trimesh.load(str(path), force="scene")
    except Exception as exc:  # noqa: BLE001 - any loader failure is the user's file
        raise ConfigError(
            f"{key}={str(path)!r} could not be loaded as a mesh ({type(exc).__name__}: {exc}); "
            "export it as OBJ, GLB, STL or PLY."
        ) from exc
    geoms = [
        g
        for g in loaded.dump(concatenate=False)
        if isinstance(g, trimesh.Trimesh) and len(g.faces) > 0
    ]
    if not geoms:
        raise ConfigError(
            f"{key}={str(path)!r} holds no triangles (empty file, points or lines only); give a "
            "surface mesh of the car."
        )
    return geoms


def prepare_target_mesh(target: Mapping[str, Any], cache_dir: str | Path) -> tuple[Path, dict]:
    """Check ``sim.target``, convert its mesh for pybullet (cached) and return the OBJ path.

    Returns the OBJ's path and a description (file, length, axes, car-frame extents).
    """
    raw = target.get("mesh")
    key = "sim.target.mesh"
    path = Path(str(raw)).expanduser()
    if not path.is_file():
        raise ConfigError(
            f"{key}={str(raw)!r} does not exist; give the path of your car's mesh file."
        )
    if path.suffix.lower() == ".fbx":
        raise ConfigError(
            f"{key}={str(raw)!r}: FBX is not read; convert it first with "
            "`assimp export car.fbx car.glb` (Debian package assimp-utils) and give the GLB."
        )
    if path.suffix.lower() not in MESH_FORMATS:
        raise ConfigError(
            f"{key}={str(raw)!r} has an unknown mesh format; use one of {list(MESH_FORMATS)}."
        )
    length = target.get("length_m")
    try:
        length = float(length)
    except (TypeError, ValueError):
        length = float("nan")
    if not (np.isfinite(length) and 0.01 <= length <= 10.0):
        raise ConfigError(
            f"sim.target.length_m={target.get('length_m')!r} must be the real car's length in "
            "metres (front to back, 0.01–10 m), e.g. sim.target.length_m=0.45."
        )
    front = axis_vector("sim.target.front_axis", target.get("front_axis", "+x"))
    up = axis_vector("sim.target.up_axis", target.get("up_axis", "+z"))
    align_rotation(front, up)  # perpendicular check before any loading
    color = np.asarray(target.get("color", (0.75, 0.1, 0.1)), float).reshape(-1)
    if color.size not in (3, 4) or not np.all((color >= 0) & (color <= 1)):
        raise ConfigError(
            f"sim.target.color={target.get('color')!r} must be 3 or 4 numbers in [0, 1] (RGB[A])."
        )
    rgba = np.round(np.r_[color[:3], 1.0] * 255).astype(np.uint8)
    settings = {
        "version": CACHE_VERSION,
        "file": _file_key(path),
        "length_m": length,
        "front": front.tolist(),
        "up": up.tolist(),
        "color": rgba.tolist(),
    }
    digest = hashlib.sha256(json.dumps(settings, sort_keys=True).encode()).hexdigest()[:16]
    final = Path(cache_dir) / f"{path.stem}-{digest}"
    obj = final / OBJ_NAME
    info_path = final / "target.json"
    if obj.is_file() and info_path.is_file():
        return obj, json.loads(info_path.read_text())
    import trimesh

    geoms = _load(path, key)
    bounds = np.array(
        [np.min([g.bounds[0] for g in geoms], 0), np.max([g.bounds[1] for g in geoms], 0)]
    )
    T = car_transform(bounds, front, up, length)  # noqa: N806
    parts = []
    for g in geoms:
        g = g.copy()
        g.apply_transform(T)
        parts.append(_to_texture(g, rgba))
    mesh = trimesh.util.concatenate(parts) if len(parts) > 1 else parts[0]
    if isinstance(mesh.visual, trimesh.visual.TextureVisuals) and not isinstance(
        mesh.visual.material, trimesh.visual.material.SimpleMaterial
    ):
        mesh.visual.material = mesh.visual.material.to_simple()
    text, files = trimesh.exchange.obj.export_obj(
        mesh, include_texture=True, return_texture=True, mtl_name="target.mtl"
    )
    info = {
        "source": str(path),
        **settings,
        "extents_m": mesh.extents.tolist(),
        "faces": int(len(mesh.faces)),
    }
    final.parent.mkdir(parents=True, exist_ok=True)
    tmp = Path(tempfile.mkdtemp(prefix=f".tmp-{final.name}-", dir=final.parent))
    mask = os.umask(0)
    os.umask(mask)
    os.chmod(tmp, 0o777 & ~mask)  # mkdtemp makes 0700
    try:
        (tmp / OBJ_NAME).write_text(text)
        for name, data in files.items():
            (tmp / name).write_bytes(data)
        (tmp / "target.json").write_text(json.dumps(info, indent=2) + "\n")
        try:
            os.replace(tmp, final)
        except OSError:  # another worker finished the same entry first: use theirs
            if not obj.is_file():
                raise
    finally:
        shutil.rmtree(tmp, ignore_errors=True)
    return obj, info


def toy_car(length: float = 0.4, front_axis: str = "+x", up_axis: str = "+z") -> Any:
    """A small textured toy car built with trimesh (the project's own model, free to ship).

    Red body, a blue cabin toward the back, a yellow bumper and headlights at the front, black
    wheels and a chequered, textured roof: front and back are easy to tell apart. Built in the
    car frame (front +x, up +z) and turned so that its front is ``front_axis`` and its up
    ``up_axis`` (for tests of those settings). Returns a ``trimesh.Scene``.
    """
    import trimesh
    from PIL import Image

    s = length / 0.4

    def box(ext, pos, rgb):
        m = trimesh.creation.box(np.asarray(ext) * s)
        m.apply_translation(np.asarray(pos) * s)
        m.visual.face_colors = [*rgb, 255]
        return m

    parts = [
        box((0.40, 0.18, 0.07), (0.0, 0.0, 0.065), (200, 30, 30)),  # body
        box((0.16, 0.15, 0.06), (-0.06, 0.0, 0.13), (40, 60, 190)),  # cabin, toward the back
        box((0.02, 0.18, 0.04), (0.205, 0.0, 0.05), (240, 200, 20)),  # front bumper
        box((0.01, 0.04, 0.02), (0.2, 0.055, 0.08), (255, 255, 230)),  # headlights
        box((0.01, 0.04, 0.02), (0.2, -0.055, 0.08), (255, 255, 230)),
    ]
    for x in (0.13, -0.13):
        for y in (0.095, -0.095):
            w = trimesh.creation.cylinder(radius=0.035 * s, height=0.025 * s, sections=16)
            w.apply_transform(trimesh.transformations.rotation_matrix(np.pi / 2, [1, 0, 0]))
            w.apply_translation(np.array([x, y, 0.035]) * s)
            w.visual.face_colors = [20, 20, 20, 255]
            parts.append(w)
    roof = trimesh.creation.box(np.array([0.14, 0.13, 0.004]) * s)
    roof.apply_translation(np.array([-0.06, 0.0, 0.162]) * s)
    cells = (np.indices((64, 64)).sum(0) // 8 % 2).astype(np.uint8)
    tex = np.stack([230 * cells + 20, 230 * cells + 20, 40 + 0 * cells], -1).astype(np.uint8)
    uv = (roof.vertices[:, :2] - roof.vertices[:, :2].min(0)) / np.ptp(roof.vertices[:, :2], 0)
    roof.visual = trimesh.visual.TextureVisuals(uv=uv, image=Image.fromarray(tex))
    parts.append(roof)
    R = align_rotation(  # noqa: N806 - car frame → the requested mesh axes
        axis_vector("front_axis", front_axis), axis_vector("up_axis", up_axis)
    ).T
    T = np.eye(4)  # noqa: N806
    T[:3, :3] = R
    for p in parts:
        p.apply_transform(T)
    return trimesh.Scene(parts)
