"""Frames from outside the twin (a video file or a folder of images) → a run folder.

The run has the layout of :mod:`nser.data.runs` (``images/``, ``frames.csv``, ``meta.json`` with
the intrinsics), so ``nser.annotate``, ``nser.label`` and ``nser.perceval`` read it like a twin
run or a real recording. Three steps per kept frame, each a pure function of the frame:

1. with a calibration that has distortion or non-square pixels, the frame is remapped onto the
   ideal square-pixel pinhole of the same camera (f = fx, the same principal point);
2. it is scaled uniformly and fitted to the project's resolution: ``crop`` (default) scales it
   to cover the target and cuts the excess off centrally, ``letterbox`` scales it to fit inside
   and pads the rest with grey; a uniform scale keeps pixels square, so the result is a pinhole
   camera again (:class:`FrameFit`);
3. the intrinsics follow the same map (f·s, c·s + offset), so IBVS sees the true geometry.

Ground truth given with the frames (polygons or boxes in the source's pixels) and masks predicted
by a YOLO model go through the same map.
"""

from __future__ import annotations

import hashlib
import math
import re
from collections.abc import Callable, Iterator
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import cv2
import numpy as np
import pandas as pd

from nser.core.errors import ConfigError
from nser.geometry.calibration import Calibration
from nser.geometry.camera import Intrinsics

IMAGE_SUFFIXES = (".jpg", ".jpeg", ".png", ".bmp", ".tif", ".tiff", ".webp")
FITS = ("crop", "letterbox")
PAD_VALUE = 114  # letterbox grey (ultralytics' own letterbox colour)
ASPECT_TOLERANCE = 0.01  # a calibration transfers to frames of the same aspect ratio only


def _natural_key(name: str) -> list:
    """``frame2`` before ``frame10``: numbers inside names compare as numbers."""
    return [int(t) if t.isdigit() else t.lower() for t in re.split(r"(\d+)", name)]


# ---- geometry (pure) -----------------------------------------------------------------------------


@dataclass(frozen=True)
class FrameFit:
    """A uniform scale of a ``src`` frame then a centred crop or pad to ``dst`` pixels.

    Coordinates are continuous (pixel i spans [i, i+1)), the convention of the project's
    intrinsics: a source point (x, y) lands at (sx·x + ox, sy·y + oy). ``sx`` and ``sy`` differ
    only by the rounding of the resized size to whole pixels (< 1 px over the frame).
    """

    src_w: int
    src_h: int
    dst_w: int
    dst_h: int
    resized_w: int
    resized_h: int
    ox: int  # offset of the resized frame in the output (< 0: cropped, > 0: padded)
    oy: int
    policy: str

    @classmethod
    def make(cls, src_w: int, src_h: int, dst_w: int, dst_h: int, policy: str) -> FrameFit:
        if policy not in FITS:
            raise ConfigError(f"ingest.fit={policy!r} is not allowed; choose one of {list(FITS)}.")
        pick = max if policy == "crop" else min
        s = pick(dst_w / src_w, dst_h / src_h)
        rw = dst_w if s == dst_w / src_w else max(1, int(round(src_w * s)))
        rh = dst_h if s == dst_h / src_h else max(1, int(round(src_h * s)))
        return cls(src_w, src_h, dst_w, dst_h, rw, rh, (dst_w - rw) // 2, (dst_h - rh) // 2, policy)

    @property
    def sx(self) -> float:
        return self.resized_w / self.src_w

    @property
    def sy(self) -> float:
        return self.resized_h / self.src_h

    def points(self, uv: np.ndarray) -> np.ndarray:
        """Source points (N, 2) → output points (N, 2), continuous pixel coordinates."""
        p = np.asarray(uv, dtype=float).reshape(-1, 2)
        return p * np.array([self.sx, self.sy]) + np.array([self.ox, self.oy])

    def intrinsics(self, f: float, cx: float, cy: float) -> Intrinsics:
        """The output frame's intrinsics of a source camera (f, cx, cy) in source pixels."""
        c = self.points(np.array([[cx, cy]]))[0]
        return Intrinsics(self.dst_w, self.dst_h, float(f * self.sx), float(c[0]), float(c[1]))

    def apply(self, image: np.ndarray, nearest: bool = False) -> np.ndarray:
        """Resize (area-averaging when shrinking) and crop/pad ``image`` to ``dst``."""
        if nearest:
            interp = cv2.INTER_NEAREST
        else:
            interp = cv2.INTER_AREA if self.sx < 1 else cv2.INTER_LINEAR
        r = cv2.resize(image, (self.resized_w, self.resized_h), interpolation=interp)
        out = np.full(
            (self.dst_h, self.dst_w, *image.shape[2:]),
            0 if nearest else PAD_VALUE,
            dtype=image.dtype,
        )
        # the overlap of the resized frame placed at (ox, oy) with the output frame
        x0, y0 = max(0, self.ox), max(0, self.oy)
        x1, y1 = (
            min(self.dst_w, self.ox + self.resized_w),
            min(self.dst_h, self.oy + self.resized_h),
        )
        out[y0:y1, x0:x1] = r[y0 - self.oy : y1 - self.oy, x0 - self.ox : x1 - self.ox]
        return out

    def to_dict(self) -> dict:
        return {
            "policy": self.policy,
            "source_size": [self.src_w, self.src_h],
            "resized_size": [self.resized_w, self.resized_h],
            "offset": [self.ox, self.oy],
            "scale": [self.sx, self.sy],
        }


def source_calibration(calib: Calibration, width: int, height: int) -> Calibration:
    """The calibration at the source frames' size (it is scaled when made at another size of the
    same aspect ratio; another aspect ratio means another crop of the sensor: refused)."""
    if (calib.width, calib.height) == (width, height):
        return calib
    a, b = calib.width / calib.height, width / height
    if abs(a / b - 1) > ASPECT_TOLERANCE:
        raise ConfigError(
            f"ingest.calibration {calib.source} was made at {calib.width}x{calib.height} px but the "
            f"frames are {width}x{height} px, another aspect ratio (another crop of the sensor); "
            "give the calibration made at the frames' size."
        )
    return calib.scaled(width, height)


class Undistorter:
    """Remaps frames of a calibrated camera onto its ideal square-pixel pinhole (f = fx, the same
    principal point), in the project's continuous pixel convention like
    :meth:`Calibration.undistort`, so frames and label points move alike."""

    def __init__(self, calib: Calibration) -> None:
        self.calib = calib
        w, h = calib.width, calib.height
        u, v = np.meshgrid(
            np.arange(w, dtype=np.float64) + 0.5, np.arange(h, dtype=np.float64) + 0.5
        )
        src = calib.distort(np.stack([u.ravel(), v.ravel()], axis=1)) - 0.5  # → pixel indices
        self.maps = (
            src[:, 0].reshape(h, w).astype(np.float32),
            src[:, 1].reshape(h, w).astype(np.float32),
        )

    def image(self, img: np.ndarray, nearest: bool = False) -> np.ndarray:
        interp = cv2.INTER_NEAREST if nearest else cv2.INTER_LINEAR
        return cv2.remap(img, *self.maps, interp, borderMode=cv2.BORDER_CONSTANT)

    def points(self, uv: np.ndarray) -> np.ndarray:
        return self.calib.undistort(uv)


# ---- sources -------------------------------------------------------------------------------------


@dataclass(frozen=True)
class Source:
    """What the run's meta records of where its frames came from."""

    kind: str  # video | images
    path: Path
    sha256: str
    width: int
    height: int
    frames: int  # frames in the source (a video's own count may be approximate)
    fps: float | None
    names: tuple[str, ...] = ()  # image files, in order (image folders)

    def to_dict(self) -> dict:
        d = {
            "kind": self.kind,
            "path": str(self.path),
            "sha256": self.sha256,
            "fps": self.fps,
            "original_size": [self.width, self.height],
            "frames": self.frames,
        }
        return d


def _sha256(paths: list[Path]) -> str:
    h = hashlib.sha256()
    for p in paths:
        if len(paths) > 1:
            h.update(p.name.encode() + b"\0")
        with open(p, "rb") as fh:
            for block in iter(lambda: fh.read(1 << 20), b""):
                h.update(block)
    return h.hexdigest()


def image_files(folder: Path) -> list[Path]:
    return sorted(
        (p for p in folder.iterdir() if p.is_file() and p.suffix.lower() in IMAGE_SUFFIXES),
        key=lambda p: _natural_key(p.name),
    )


def _read_image(path: Path) -> np.ndarray:
    img = cv2.imread(str(path), cv2.IMREAD_COLOR)
    if img is None:
        raise ConfigError(
            f"ingest.source: the image {path} cannot be read (not an image OpenCV decodes, or "
            "damaged); remove it from the folder or convert it to jpg/png."
        )
    return img


def open_source(path: str | Path, fps: float | None = None) -> Source:
    """Check a video file or an image folder and describe it (size, frame count, fps, hash)."""
    p = Path(path).expanduser()
    if not p.exists():
        raise ConfigError(
            f"ingest.source={str(path)!r} does not exist; give a video file or a folder of images."
        )
    if p.is_dir():
        files = image_files(p)
        if not files:
            raise ConfigError(
                f"ingest.source={str(p)!r} is an empty folder: it holds no images "
                f"({', '.join(IMAGE_SUFFIXES)}); give a folder of frames or a video file."
            )
        first = _read_image(files[0])
        h, w = first.shape[:2]
        return Source(
            "images",
            p.resolve(),
            _sha256(files),
            w,
            h,
            len(files),
            fps,
            tuple(f.name for f in files),
        )
    cap = cv2.VideoCapture(str(p))
    try:
        ok, frame = cap.read() if cap.isOpened() else (False, None)
        if not ok or frame is None:
            raise ConfigError(
                f"ingest.source={str(p)!r} cannot be read as a video (OpenCV's FFmpeg reader opens "
                "no frame of it: damaged, empty or an unsupported codec); re-encode it, e.g. "
                "`ffmpeg -i IN -c:v libx264 out.mp4`, or give a folder of images."
            )
        n = int(cap.get(cv2.CAP_PROP_FRAME_COUNT) or 0)
        native = float(cap.get(cv2.CAP_PROP_FPS) or 0.0)
    finally:
        cap.release()
    h, w = frame.shape[:2]
    return Source(
        "video", p.resolve(), _sha256([p]), w, h, n, fps or (native if native > 0 else None)
    )


def iter_frames(
    src: Source, stride: int = 1, start: int = 0, max_frames: int | None = None
) -> Iterator[tuple[int, str, np.ndarray]]:
    """(source index, source name, BGR frame) of every ``stride``-th frame from ``start``."""
    kept = 0

    def want(i: int) -> bool:
        return i >= start and (i - start) % stride == 0

    if src.kind == "images":
        for i, name in enumerate(src.names):
            if max_frames is not None and kept >= max_frames:
                return
            if not want(i):
                continue
            img = _read_image(src.path / name)
            if img.shape[:2] != (src.height, src.width):
                raise ConfigError(
                    f"ingest.source: {src.path / name} is {img.shape[1]}x{img.shape[0]} px but the "
                    f"folder's first image is {src.width}x{src.height}; one run is one camera at "
                    "one size: split the folder."
                )
            kept += 1
            yield i, name, img
        return
    cap = cv2.VideoCapture(str(src.path))
    try:
        i = 0
        while max_frames is None or kept < max_frames:
            if not cap.grab():  # decode only what is kept
                break
            if want(i):
                ok, img = cap.retrieve()
                if not ok or img is None:
                    break
                kept += 1
                yield i, f"{i:06d}", img
            i += 1
    finally:
        cap.release()


def check_fit_args(width: int, height: int, stride: int, start: int, max_frames) -> None:
    for key, v, lo in (
        ("camera.width", width, 8),
        ("camera.height", height, 8),
        ("ingest.stride", stride, 1),
        ("ingest.start", start, 0),
    ):
        if not (isinstance(v, int) and not isinstance(v, bool) and v >= lo):
            raise ConfigError(f"{key}={v!r} must be an integer >= {lo}.")
    if max_frames is not None and not (isinstance(max_frames, int) and max_frames >= 1):
        raise ConfigError(
            f"ingest.max_frames={max_frames!r} must be null (all) or an integer >= 1."
        )


def assumed_intrinsics(width: int, height: int, hfov_deg: float) -> tuple[float, float, float]:
    """(f, cx, cy) of a source frame without calibration: the stated horizontal field of view,
    principal point at the centre."""
    if not (0 < float(hfov_deg) < 180):
        raise ConfigError(f"ingest.hfov_deg={hfov_deg!r} must lie in (0, 180) degrees.")
    f = (width / 2.0) / math.tan(math.radians(float(hfov_deg)) / 2.0)
    return f, width / 2.0, height / 2.0


# ---- the import ----------------------------------------------------------------------------------


def run_name(source: str | Path, name: str | None) -> str:
    """The run folder's name: ``name``, or the source's file or folder name made path-safe."""
    raw = name if name else Path(str(source)).expanduser().resolve().stem
    safe = re.sub(r"[^A-Za-z0-9_.-]+", "_", str(raw)).strip("._")
    if not safe:
        raise ConfigError(f"ingest.name={name!r} gives no usable folder name; choose another.")
    return safe


def _calibration(i: dict, src: Source) -> Calibration | None:
    if not i.get("calibration"):
        return None
    from nser.geometry.calibration import load_calibration

    size = i.get("calibration_size")
    calib = load_calibration(i["calibration"], tuple(size) if size else None)
    return source_calibration(calib, src.width, src.height)


def _labels(i: dict, src: Source) -> dict:
    """Ground truth given with the source frames, by source frame stem."""
    if not i.get("labels"):
        return {}
    if src.kind != "images":
        raise ConfigError(
            "ingest.labels goes with a folder of images (labels name the image files); a video's "
            "frames have no file names. Extract the frames first (e.g. `ffmpeg -i IN.mp4 "
            "frames/%06d.png`), label those, and import the folder."
        )
    from nser.data.ground_truth import read_truth

    truths = read_truth(src.path, i["labels"], str(i.get("labels_format", "auto")))
    return {t.name: t for t in truths}


def _truth_in_run(t, fit: FrameFit, und: Undistorter | None, src_shape: tuple[int, int]):
    """(mask or None, box or None) of a source frame's truth in the run frame's pixels."""
    from nser.data.ground_truth import mask_box, rasterise

    dst = (fit.dst_h, fit.dst_w)
    if not t.has_car:
        return np.zeros(dst, bool), None
    if t.polygons:
        polys = [fit.points(und.points(p) if und else p) for p in t.polygons]
        m = rasterise(polys, dst)
        return m, mask_box(m)
    if t.has_mask:  # an RLE or mask file: warp it like the frame
        m = t.mask(src_shape).astype(np.uint8)
        if und is not None:
            m = und.image(m, nearest=True)
        m = fit.apply(m, nearest=True) > 0
        return m, mask_box(m)
    x1, y1, x2, y2 = t.box
    corners = np.array([[x1, y1], [x2, y1], [x2, y2], [x1, y2]], float)
    p = fit.points(und.points(corners) if und else corners)
    lo = np.clip(p.min(axis=0), 0, [fit.dst_w, fit.dst_h])
    hi = np.clip(p.max(axis=0), 0, [fit.dst_w, fit.dst_h])
    return None, (np.array([*lo, *hi]) if (hi > lo).all() else None)


def import_source(
    i: dict,
    width: int,
    height: int,
    runs_dir: Path,
    make_segmenter: Callable[[], Callable[[np.ndarray], Any]] | None = None,
) -> dict:
    """Import one video or image folder as ``runs_dir/<name>`` (atomically; a complete run of the
    same specification is kept, one of another specification is a clear error).

    ``make_segmenter`` builds the segmenter (RGB → a result with ``.mask``, or None) whose masks
    are written when ``ingest.yolo_weights`` is set; it is called only when frames are imported,
    so a kept run never loads a model. The data layer knows no model: the job passes it in."""
    from nser.core.io import atomic_dir
    from nser.data.runs import RunWriter, check_run, spec_hash, yolo_label

    if not i.get("source"):
        raise ConfigError(
            "ingest.source is not set: give a video file (mp4, ...) or a folder of images "
            "(ingest.source=PATH)."
        )
    stride, start, max_frames = i.get("stride", 1), i.get("start", 0), i.get("max_frames")
    check_fit_args(width, height, stride, start, max_frames)
    fmt = str(i.get("image_format", "jpg"))
    if fmt not in ("jpg", "png"):
        raise ConfigError(f"ingest.image_format={fmt!r} is not allowed; choose jpg or png.")
    if i.get("labels") and i.get("yolo_weights"):
        raise ConfigError(
            "ingest.labels and ingest.yolo_weights both give masks; choose one (labels are ground "
            "truth, YOLO masks are only a starting point for nser.annotate)."
        )
    src = open_source(i["source"], i.get("fps"))
    name = run_name(i["source"], i.get("name"))
    calib = _calibration(i, src)
    und = Undistorter(calib) if calib is not None and not calib.is_ideal else None
    if calib is not None:
        f, cx, cy = calib.fx, calib.cx, calib.cy
    else:
        f, cx, cy = assumed_intrinsics(src.width, src.height, float(i["hfov_deg"]))
    fit = FrameFit.make(src.width, src.height, width, height, str(i.get("fit", "crop")))
    intr = fit.intrinsics(f, cx, cy)
    labels = _labels(i, src)

    def file_hash(p: str | None) -> str | None:
        if not p:
            return None
        q = Path(p).expanduser()
        return (
            _sha256([q]) if q.is_file() else _sha256(sorted(x for x in q.rglob("*") if x.is_file()))
        )

    spec = {
        "source_sha256": src.sha256,
        "stride": stride,
        "start": start,
        "max_frames": max_frames,
        "size": [width, height],
        "fit": fit.policy,
        "calibration": calib.to_dict() if calib else None,
        "hfov_deg": None if calib else float(i["hfov_deg"]),
        "labels_sha256": file_hash(i.get("labels")),
        "yolo_weights_sha256": file_hash(i.get("yolo_weights")),
        "image_format": fmt,
        "jpeg_quality": int(i.get("jpeg_quality", 95)),
        "fps": src.fps,
        "gimbal_deg": float(i["gimbal_deg"]),
        "altitude": None if i.get("altitude") is None else float(i["altitude"]),
        "split": str(i.get("split", "train")),
    }
    h = spec_hash(spec)
    final = runs_dir / name
    if final.exists():
        meta = check_run(final, h)  # a clear DataError when damaged or made otherwise
        return {"name": name, "run": str(final), "frames": meta["n_frames"], "skipped": True}
    seg = None
    if i.get("yolo_weights"):
        if make_segmenter is None:
            raise ConfigError(
                "ingest.yolo_weights is set but no segmenter was given to import_source "
                "(python -m nser.ingest builds the YOLO wrapper from those weights)."
            )
        seg = make_segmenter()
    masks_from = "labels" if labels else ("yolo" if seg else None)
    boxes: list[dict] = []
    with atomic_dir(final) as tmp:
        writer = RunWriter(tmp, fmt, int(i.get("jpeg_quality", 95)), ground_truth=False)
        if masks_from:
            (tmp / "masks").mkdir()
            (tmp / "labels").mkdir()
        for idx, src_name, bgr in iter_frames(src, stride, start, max_frames):
            if und is not None:
                bgr = und.image(bgr)
            rgb = cv2.cvtColor(fit.apply(bgr), cv2.COLOR_BGR2RGB)
            fps = src.fps
            row = {
                "t": round(idx / fps, 4) if fps else float(idx),
                "source_index": idx,
                "source_name": src_name,
            }
            mask, box = None, None
            truth = labels.get(Path(src_name).stem) if labels else None
            if truth is not None:
                mask, box = _truth_in_run(truth, fit, und, (src.height, src.width))
            elif seg is not None:
                r = seg(rgb)
                mask = np.zeros(rgb.shape[:2], bool) if r is None else r.mask
            k = writer.add(rgb, None, row)
            stem = f"{k:06d}"
            if mask is not None:
                cv2.imwrite(str(tmp / "masks" / f"{stem}.png"), mask.astype(np.uint8) * 255)
                (tmp / "labels" / f"{stem}.txt").write_text(yolo_label(mask))
                writer.rows[-1]["car_pixels"] = int(mask.sum())
            elif truth is not None:  # boxes only
                xy = [None] * 4 if box is None else [float(v) for v in box]
                boxes.append(
                    {"image": f"{stem}.{fmt}", "x1": xy[0], "y1": xy[1], "x2": xy[2], "y2": xy[3]}
                )
        if not writer.rows:
            raise ConfigError(
                f"ingest.source={str(src.path)!r}: no frame kept (it holds {src.frames} frames; "
                f"ingest.start={start}, ingest.stride={stride}); lower ingest.start."
            )
        if any("car_pixels" not in r for r in writer.rows):  # a partial column reads as NaN
            for r in writer.rows:
                r.pop("car_pixels", None)
        if boxes:
            from nser.data.ground_truth import BOXES_CSV

            pd.DataFrame(boxes, columns=["image", "x1", "y1", "x2", "y2"]).to_csv(
                tmp / BOXES_CSV, index=False, float_format="%.2f"
            )
        meta = {
            "name": name,
            "split": str(i.get("split", "train")),
            "kind": "imported",
            "source": src.to_dict(),
            "stride": stride,
            "start": start,
            "fit": fit.to_dict(),
            "intrinsics": intr.to_dict(),
            "K": intr.K,
            "intrinsics_from": "calibration"
            if calib
            else f"assumed horizontal field of view {float(i['hfov_deg'])} deg",
            "calibration": calib.to_dict() if calib else None,
            "undistorted": und is not None,
            "gimbal_deg": float(i["gimbal_deg"]),
            "masks_from": masks_from,
            "labels": str(i["labels"]) if labels else None,
            "spec": spec,
            "spec_hash": h,
        }
        if i.get("altitude") is not None:
            meta["altitude"] = float(i["altitude"])
        writer.finish(meta)
    return {"name": name, "run": str(final), "frames": len(writer.rows), "skipped": False}
