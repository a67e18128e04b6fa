"""The run format shared by twin data generation, teacher flights and real recordings.

One folder per run::

    RUN/images/000000.jpg   frames (RGB; jpg or png)
    RUN/masks/000000.png    car mask, 0 / 255
    RUN/parts/000000.png    part map, 0 background / 1 front / 2 back
    RUN/labels/000000.txt   YOLO-seg polygon label (class 0 = car), empty when no car
    RUN/frames.csv          per-frame table: time, poses, commands, pixel counts (or .parquet)
    RUN/meta.json           intrinsics, gimbal, quality, seed, start pose, spec, "complete": true

A run folder is built under a temporary name and renamed when complete (:func:`atomic_dir`), so a
folder with this layout but without ``complete`` in its meta was damaged from outside.
"""

from __future__ import annotations

import hashlib
import json
from collections.abc import Mapping, Sequence
from pathlib import Path

import cv2
import numpy as np
import pandas as pd

from nser.core.errors import DataError
from nser.core.io import atomic_write_text, read_json

RUN_FORMAT_VERSION = 1
CLASS_NAMES = {0: "car"}
SUBDIRS = ("images", "masks", "parts", "labels")


def spec_hash(spec: Mapping) -> str:
    """A short stable hash of a run's specification (what the run folder must match to resume)."""
    return hashlib.sha1(json.dumps(spec, sort_keys=True, default=str).encode()).hexdigest()[:12]


def frame_name(i: int) -> str:
    return f"{i:06d}"


def mask_polygon(
    mask: np.ndarray, min_pixels: int = 20, epsilon_px: float = 0.7
) -> np.ndarray | None:
    """Polygon (N, 2) of the largest car region, simplified to ``epsilon_px``; None if too small."""
    m = mask.astype(np.uint8)
    if int(m.sum()) < min_pixels:
        return None
    contours, _ = cv2.findContours(m, cv2.RETR_EXTERNAL, cv2.CHAIN_APPROX_NONE)
    if not contours:
        return None
    c = max(contours, key=cv2.contourArea)
    c = cv2.approxPolyDP(c, epsilon_px, True).reshape(-1, 2)
    return c.astype(np.float64) if len(c) >= 3 else None


def yolo_label(mask: np.ndarray, min_pixels: int = 20) -> str:
    """YOLO-seg label text: ``0 x1 y1 x2 y2 ...`` normalised to [0, 1]; '' when no car."""
    poly = mask_polygon(mask, min_pixels)
    if poly is None:
        return ""
    h, w = mask.shape
    # contour vertices are pixel indices; pixel (i, j) spans [i, i+1): use its centre
    xy = (poly + 0.5) / np.array([w, h])
    xy = np.clip(xy, 0.0, 1.0)
    return "0 " + " ".join(f"{v:.6f}" for v in xy.reshape(-1)) + "\n"


def write_table(df: pd.DataFrame, run_dir: Path, fmt: str) -> Path:
    if fmt == "parquet":
        path = run_dir / "frames.parquet"
        df.to_parquet(path, index=False)
    else:
        path = run_dir / "frames.csv"
        df.to_csv(path, index=False, float_format="%.6g")
    return path


class DamagedRunError(DataError):
    """A run folder whose content is incomplete or unreadable (regenerate it, or it is refused)."""


class StaleRunError(DataError):
    """A run folder made with another specification or configuration (never mixed in)."""


# the drone's yaw (rad) in a run's frame table: the twin generator's, the real recorder's
YAW_COLUMNS = ("drone_yaw", "yaw")
# its camera's height above the ground (m): the twin's camera, else the drone's (the recorder's z)
HEIGHT_COLUMNS = ("cam_z", "drone_z", "z")


# a run's frame table, in the order read_table looks for it
TABLE_FILES = ("frames.parquet", "frames.csv")


def read_table(run_dir: Path) -> pd.DataFrame:
    for name, reader in zip(TABLE_FILES, (pd.read_parquet, pd.read_csv), strict=True):
        path = run_dir / name
        if path.is_file():
            try:
                return reader(path)
            except (pd.errors.EmptyDataError, pd.errors.ParserError, OSError, ValueError) as exc:
                raise DamagedRunError(
                    f"{path} cannot be read ({type(exc).__name__}: {' '.join(str(exc).split())}); "
                    "the run is damaged. Delete the run folder and re-run to regenerate it."
                ) from exc
    raise DataError(f"{run_dir} has no frames.csv or frames.parquet; it is not a run folder.")


# (magic at the start, a marker that must be in the last bytes): a cheap "does it decode" check
_SIGNATURES = {
    "jpg": (b"\xff\xd8\xff", b"\xff\xd9"),
    "png": (b"\x89PNG\r\n\x1a\n", b"IEND"),
}


def file_problem(path: Path) -> str | None:
    """Why ``path`` is not a whole image (missing, empty, wrong header, cut short), or None.

    Reads the first and last bytes only, so checking every frame of a run stays cheap."""
    kind = path.suffix.lower().lstrip(".").replace("jpeg", "jpg")
    try:
        size = path.stat().st_size
    except OSError:
        return "is missing"
    if kind == "txt":
        return None  # a YOLO label is empty when no car is in view
    if size == 0:
        return "is empty"
    if kind not in _SIGNATURES:
        return None
    head, tail_marker = _SIGNATURES[kind]
    with path.open("rb") as fh:
        start = fh.read(len(head))
        fh.seek(max(0, size - 64))
        tail = fh.read()
    if start != head:
        return f"is not a {kind} file (bad header)"
    if tail_marker not in tail:
        return f"is cut short (no {kind} end marker)"
    return None


def check_run(
    run_dir: Path,
    expected_hash: str | None = None,
    expected_config: Mapping | None = None,
) -> dict:
    """Validate a complete run folder and its content; return its meta.

    Complete means: ``meta.json`` says complete; the frame table has the ``n_frames`` rows the
    meta says, numbered 0..n-1; every file of those frames exists and is a whole image (size,
    header and end marker). ``expected_hash`` (the spec's) and ``expected_config`` (the job's
    configuration that shapes the frames, :func:`config_material`) must match what made the run.
    Raises :class:`StaleRunError` or :class:`DamagedRunError` naming what is wrong."""
    from nser.core.resume import config_key, describe_changes

    what = f"run folder {run_dir}"
    fix = "Delete the folder and re-run to regenerate it."
    meta_path = run_dir / "meta.json"
    if not meta_path.is_file():
        raise DamagedRunError(
            f"{what} has no meta.json, so it is damaged (runs are written atomically, something else changed it). {fix}"
        )
    try:
        meta = read_json(meta_path)
    except DataError as exc:
        raise DamagedRunError(f"{what}: {exc}") from exc
    if not isinstance(meta, dict) or not meta.get("complete"):
        raise DamagedRunError(f"{what} is not marked complete in meta.json. {fix}")
    elsewhere = (
        "Write to another folder (e.g. generate.name=NEW or hydra.run.dir=DIR) or delete this one."
    )
    if expected_hash is not None and meta.get("spec_hash") != expected_hash:
        raise StaleRunError(
            f"{what} was generated with another configuration (spec_hash {meta.get('spec_hash')} != {expected_hash}). {elsewhere}"
        )
    if expected_config is not None and meta.get("config_hash") != config_key(expected_config):
        changes = (
            describe_changes(meta["config"], expected_config)
            if isinstance(meta.get("config"), dict)
            else "it records no camera/sim/drone configuration: made by an older version"
        )
        raise StaleRunError(
            f"{what} was generated with another configuration ({changes}); its frames are not mixed with new ones. {elsewhere}"
        )
    try:
        n = int(meta.get("n_frames", -1))
    except (TypeError, ValueError):
        n = -1
    if n < 0:
        raise DamagedRunError(f"{what}: meta.json has no valid n_frames. {fix}")
    table = read_table(run_dir)
    name = "frames.parquet" if (run_dir / "frames.parquet").is_file() else "frames.csv"
    frames = table["frame"].tolist() if "frame" in table.columns else None
    if len(table) != n or frames != list(range(n)):
        raise DamagedRunError(
            f"{what}: its {name} has {len(table)} rows but meta.json says {n} frames (numbered 0..{n - 1}); it is damaged. {fix}"
        )
    ext = meta.get("image_format", "jpg")
    subs = (("images", ext), ("masks", "png"), ("parts", "png"), ("labels", "txt"))
    for sub, suffix in subs if meta.get("ground_truth", True) else subs[:1]:
        for i in range(n):
            path = run_dir / sub / f"{frame_name(i)}.{suffix}"
            problem = file_problem(path)
            if problem:
                raise DamagedRunError(f"{what}: {sub}/{path.name} {problem}; it is damaged. {fix}")
    return meta


def write_dataset_yaml(root: Path, train: Sequence[Path], val: Sequence[Path]) -> Path:
    """The ultralytics dataset yaml over run folders (``images/`` ↔ ``labels/`` side by side)."""
    import yaml

    doc = {
        "path": str(root.resolve()),
        "train": [str(Path(p).resolve() / "images") for p in train],
        "val": [str(Path(p).resolve() / "images") for p in (val or train)],
        "names": dict(CLASS_NAMES),
    }
    return atomic_write_text(root / "dataset.yaml", yaml.safe_dump(doc, sort_keys=False))


class RunWriter:
    """Writes the frames of one run (into a temporary folder that the caller renames)."""

    def __init__(
        self,
        root: Path,
        image_format: str = "jpg",
        jpeg_quality: int = 95,
        ground_truth: bool = True,
    ) -> None:
        self.root = Path(root)
        self.fmt, self.q, self.gt = image_format, int(jpeg_quality), ground_truth
        for sub in SUBDIRS if ground_truth else ("images",):
            (self.root / sub).mkdir(parents=True, exist_ok=True)
        self.rows: list[dict] = []

    def add(self, rgb: np.ndarray, part: np.ndarray | None, row: Mapping) -> int:
        """Write one frame (RGB, and with ground truth its mask, part map and YOLO label)."""
        i = len(self.rows)
        name = frame_name(i)
        opts = [cv2.IMWRITE_JPEG_QUALITY, self.q] if self.fmt == "jpg" else []
        cv2.imwrite(
            str(self.root / "images" / f"{name}.{self.fmt}"),
            cv2.cvtColor(rgb, cv2.COLOR_RGB2BGR),
            opts,
        )
        extra = {}
        if self.gt and part is not None:
            mask = part > 0
            cv2.imwrite(str(self.root / "masks" / f"{name}.png"), mask.astype(np.uint8) * 255)
            cv2.imwrite(str(self.root / "parts" / f"{name}.png"), part.astype(np.uint8))
            (self.root / "labels" / f"{name}.txt").write_text(yolo_label(mask))
            extra = {
                "car_pixels": int(mask.sum()),
                "front_pixels": int((part == 1).sum()),
                "back_pixels": int((part == 2).sum()),
            }
        self.rows.append({"frame": i, **row, **extra})
        return i

    def finish(self, meta: Mapping, table_format: str = "csv") -> None:
        """Write the frame table, then ``meta.json`` with ``complete: true`` (always last)."""
        from nser.core.io import write_json

        write_table(pd.DataFrame(self.rows), self.root, table_format)
        write_json(
            self.root / "meta.json",
            {
                "format_version": RUN_FORMAT_VERSION,
                "complete": True,
                "n_frames": len(self.rows),
                "image_format": self.fmt,
                "ground_truth": self.gt,
                **meta,
            },
        )
