"""Ground truth of labelled frames in the formats people have: the project's run folders,
YOLO-seg (or YOLO box) text files, COCO JSON (polygons, RLE and boxes) and plain boxes.

Every reader returns one :class:`Truth` per labelled frame, in the frame's own pixels
(continuous coordinates: pixel i spans [i, i+1)). The project follows one car, so the target of
a frame is its largest labelled object; a frame labelled with no object has no car (a negative).
Frames without a label are not evaluated; a label naming a frame that does not exist is an error.

Plain boxes, the format for labels that have no outline:

- a CSV file with the columns ``image,x1,y1,x2,y2`` (the box corners in pixels; one row per
  object, a row with empty coordinates marks a frame without a car), or
- a folder of ``<frame stem>.txt`` files holding one ``x1 y1 x2 y2`` line per object (pixels;
  an empty file: no car).
"""

from __future__ import annotations

import json
from collections.abc import Iterable
from dataclasses import dataclass, field
from pathlib import Path
from typing import TYPE_CHECKING

import cv2
import numpy as np
import pandas as pd

from nser.core.errors import ConfigError
from nser.data.ingest import IMAGE_SUFFIXES, image_files
from nser.geometry.camera import Intrinsics
from nser.geometry.footprint import GroundView
from nser.geometry.split import split_by_front_point

if TYPE_CHECKING:
    from nser.data.splitter_data import NoseView

FORMATS = ("auto", "run", "yolo", "coco", "boxes")
BOXES_CSV = "boxes.csv"  # plain boxes inside a run folder (imported box labels)


@dataclass(frozen=True)
class View:
    """The camera of one frame, where the run recorded it: what casts the frame's keypoints onto
    the ground (the heading order, :mod:`nser.geometry.heading`)."""

    intr: Intrinsics  # at the run's resolution (meta.json)
    yaw: float  # the drone's yaw, rad
    pitch_down: float  # the gimbal's tilt below the horizon, rad
    height: float | None = None  # the camera's height above the ground, m (where recorded)
    car_heading: float | None = None  # the car's nose heading, rad (where recorded: the twin)

    def ground(self) -> GroundView | None:
        """What casts this frame's pixels onto the ground (the car's size prior), where the run
        recorded the camera's height."""
        if self.height is None or not self.height > 0:
            return None
        return GroundView(self.intr, self.pitch_down, self.height)

    def nose(self) -> NoseView | None:
        """What places the car's nose on screen for a splitter told the heading
        (:class:`~nser.data.splitter_data.NoseView`), where the run recorded the car's heading."""
        if self.car_heading is None:
            return None
        from nser.data.splitter_data import NoseView

        return NoseView(self.intr, self.yaw, self.pitch_down, self.car_heading)


@dataclass
class Truth:
    """One labelled frame: the target's box and, where known, its outline, mask and parts."""

    image: Path
    box: np.ndarray | None  # x1 y1 x2 y2 (continuous px), None: no car in the frame
    polygons: tuple[np.ndarray, ...] = ()  # the target's outline(s) (N, 2), continuous px
    mask_path: Path | None = None  # 0/255 mask file (run folders)
    part_path: Path | None = None  # 0/1/2 part map file (run folders)
    front: tuple[float, float] | None = None  # a front point (continuous px), e.g. annotate's
    rle: np.ndarray | None = field(default=None, repr=False)  # a decoded COCO RLE mask
    run: str = ""  # the run folder's name, for frames read from runs
    view: View | None = None  # the frame's camera (run folders with the drone's yaw)

    @property
    def name(self) -> str:
        return self.image.stem

    @property
    def label(self) -> str:
        """The frame's name in tables and pictures (run/frame for runs)."""
        return f"{self.run}/{self.name}" if self.run else self.name

    @property
    def has_car(self) -> bool:
        return self.box is not None

    @property
    def has_mask(self) -> bool:
        return self.mask_path is not None or self.rle is not None or bool(self.polygons)

    def mask(self, shape: tuple[int, int]) -> np.ndarray | None:
        """The target's mask (bool, ``shape``); None where only a box is known."""
        if self.mask_path is not None:
            m = cv2.imread(str(self.mask_path), cv2.IMREAD_UNCHANGED)
            if m is None:
                raise ConfigError(f"ground-truth mask {self.mask_path} cannot be read.")
            return _fit_shape(m > 0, shape, self.mask_path)
        if self.rle is not None:
            return _fit_shape(self.rle, shape, self.image)
        if self.polygons:
            return rasterise(self.polygons, shape)
        return None if self.has_car else np.zeros(shape, bool)

    def part(self, shape: tuple[int, int]) -> np.ndarray | None:
        """Front/back part map (0/1/2) where parts or a front point are known, else None."""
        if self.part_path is not None and self.part_path.is_file():
            p = cv2.imread(str(self.part_path), cv2.IMREAD_UNCHANGED)
            return None if p is None else _fit_shape(p, shape, self.part_path)
        if self.front is not None:
            m = self.mask(shape)
            if m is not None:
                # split_by_front_point works in pixel-index coordinates (centres at integers)
                return split_by_front_point(m, (self.front[0] - 0.5, self.front[1] - 0.5))
        return None


def _fit_shape(a: np.ndarray, shape: tuple[int, int], what: Path) -> np.ndarray:
    if a.shape[:2] != tuple(shape):
        raise ConfigError(
            f"ground truth {what} is {a.shape[1]}x{a.shape[0]} px but its frame is "
            f"{shape[1]}x{shape[0]}; labels must be at the frames' resolution."
        )
    return a


def rasterise(polygons: Iterable[np.ndarray], shape: tuple[int, int]) -> np.ndarray:
    """Filled polygons (continuous px) as a bool mask; sub-pixel vertices (4 fractional bits)."""
    m = np.zeros(shape, np.uint8)
    pts = [np.round((np.asarray(p, float) - 0.5) * 16).astype(np.int32) for p in polygons]
    if pts:
        cv2.fillPoly(m, pts, 1, lineType=cv2.LINE_8, shift=4)
    return m > 0


def polygon_box(polygons: Iterable[np.ndarray]) -> np.ndarray:
    p = np.concatenate([np.asarray(q, float).reshape(-1, 2) for q in polygons])
    return np.array([*p.min(axis=0), *p.max(axis=0)])


def mask_box(mask: np.ndarray) -> np.ndarray | None:
    """x1 y1 x2 y2 of a mask's pixels (continuous: the last pixel's far edge), None if empty."""
    ys, xs = np.nonzero(mask)
    if len(xs) == 0:
        return None
    return np.array([xs.min(), ys.min(), xs.max() + 1.0, ys.max() + 1.0])


def _area(box: np.ndarray) -> float:
    return float(max(0.0, box[2] - box[0]) * max(0.0, box[3] - box[1]))


def _poly_area(poly: np.ndarray) -> float:
    return float(abs(cv2.contourArea(np.asarray(poly, np.float32).reshape(-1, 1, 2))))


def _target(objects: list[tuple[np.ndarray, tuple[np.ndarray, ...]]]) -> tuple:
    """(box, polygons) of the largest object (by outline area, else box area); (None, ())."""
    if not objects:
        return None, ()

    def size(o):
        return sum(_poly_area(p) for p in o[1]) if o[1] else _area(o[0])

    return max(objects, key=size)


def _image_index(images: Path) -> dict[str, Path]:
    if not images.is_dir():
        raise ConfigError(f"perceval.source: {images} is not a folder of images.")
    return {p.stem: p for p in image_files(images)}


def _missing_frame(label: Path | str, frame: str, images: Path) -> ConfigError:
    return ConfigError(
        f"the label {label} points at the frame {frame!r}, which is not in {images} (looked for "
        f"{frame} with a suffix {', '.join(IMAGE_SUFFIXES)}); give the folder of the labelled "
        "frames (perceval.source) or remove the stray label."
    )


def _image_size(path: Path) -> tuple[int, int]:
    img = cv2.imread(str(path), cv2.IMREAD_UNCHANGED)
    if img is None:
        raise ConfigError(f"the labelled frame {path} cannot be read as an image.")
    return img.shape[1], img.shape[0]


# ---- YOLO ------------------------------------------------------------------------------------


def _txt_kind(tokens: list[str], where: str) -> str:
    """'yolo' (class + normalised box or polygon), 'boxes' (x1 y1 x2 y2 pixels) or an error."""
    n = len(tokens)
    try:
        [float(t) for t in tokens]
    except ValueError as exc:
        raise ConfigError(
            f"{where}: the line {' '.join(tokens)!r} is not numbers; unknown label format."
        ) from exc
    if n == 4:
        return "boxes"
    if n == 5 or (n >= 7 and n % 2 == 1):
        return "yolo"
    raise ConfigError(
        f"{where}: a line of {n} numbers is no label format nser reads (YOLO-seg: class x1 y1 x2 "
        "y2 ... normalised; YOLO box: class cx cy w h; plain box: x1 y1 x2 y2 in pixels); "
        "perceval.format=auto|yolo|coco|boxes|run."
    )


def _txt_format(folder: Path) -> str:
    for f in sorted(folder.glob("*.txt")):
        for line in f.read_text().splitlines():
            if line.strip():
                return _txt_kind(line.split(), str(f))
    return "yolo"  # only empty files: frames without a car in either format


def read_yolo(labels: Path, images: Path, classes: set[int] | None = None) -> list[Truth]:
    """YOLO-seg polygons (``c x1 y1 ...``) or YOLO boxes (``c cx cy w h``), normalised to [0, 1]."""
    index = _image_index(images)
    out = []
    for f in sorted(labels.glob("*.txt")):
        if f.name == "classes.txt":
            continue
        img = index.get(f.stem)
        if img is None:
            raise _missing_frame(f, f.stem, images)
        w, h = _image_size(img)
        objects = []
        for k, line in enumerate(f.read_text().splitlines(), 1):
            tok = line.split()
            if not tok:
                continue
            if _txt_kind(tok, f"{f}:{k}") != "yolo":
                raise ConfigError(
                    f"{f}:{k}: a plain box line in a YOLO label; use one format per folder."
                )
            cls, v = int(float(tok[0])), np.array([float(t) for t in tok[1:]])
            if classes is not None and cls not in classes:
                continue
            if len(v) == 4:
                cx, cy, bw, bh = v * [w, h, w, h]
                objects.append((np.array([cx - bw / 2, cy - bh / 2, cx + bw / 2, cy + bh / 2]), ()))
            else:
                poly = v.reshape(-1, 2) * [w, h]
                objects.append((polygon_box([poly]), (poly,)))
        box, polys = _target(objects)
        out.append(Truth(img, box, polys))
    return out


# ---- plain boxes -----------------------------------------------------------------------------


def read_boxes(labels: Path, images: Path) -> list[Truth]:
    """Plain boxes: a CSV ``image,x1,y1,x2,y2`` or a folder of ``x1 y1 x2 y2`` txt files."""
    index = _image_index(images)
    per: dict[str, list] = {}
    if labels.is_file():
        try:
            table = pd.read_csv(labels)
        except (pd.errors.ParserError, pd.errors.EmptyDataError, UnicodeDecodeError) as exc:
            raise ConfigError(f"the box table {labels} cannot be read as CSV ({exc}).") from exc
        missing = {"image", "x1", "y1", "x2", "y2"} - set(table.columns)
        if missing:
            raise ConfigError(
                f"the box table {labels} lacks the columns {sorted(missing)}; plain boxes are a CSV "
                "with image,x1,y1,x2,y2 (pixels; empty coordinates: no car)."
            )
        for r in table.itertuples():
            stem = Path(str(r.image)).stem
            if stem not in index:
                raise _missing_frame(labels, str(r.image), images)
            row = per.setdefault(stem, [])
            xy = np.array([r.x1, r.y1, r.x2, r.y2], float)
            if np.isfinite(xy).all():
                row.append((xy, ()))
    else:
        for f in sorted(labels.glob("*.txt")):
            if f.stem not in index:
                raise _missing_frame(f, f.stem, images)
            row = per.setdefault(f.stem, [])
            for k, line in enumerate(f.read_text().splitlines(), 1):
                tok = line.split()
                if tok and _txt_kind(tok, f"{f}:{k}") != "boxes":
                    raise ConfigError(f"{f}:{k}: not a plain box line (x1 y1 x2 y2 in pixels).")
                if tok:
                    row.append((np.array([float(t) for t in tok]), ()))
    out = []
    for stem, objects in sorted(per.items()):
        for b, _ in objects:
            if not (b[2] > b[0] and b[3] > b[1]):
                raise ConfigError(
                    f"the box {b.tolist()} of {stem} in {labels} is not x1 < x2, y1 < y2."
                )
        out.append(Truth(index[stem], _target(objects)[0]))
    return out


# ---- COCO ------------------------------------------------------------------------------------


def _rle_counts(s: str) -> list[int]:
    """COCO's compressed RLE string → run lengths (the LEB128-like code of pycocotools)."""
    counts: list[int] = []
    p = 0
    while p < len(s):
        x, k, more = 0, 0, True
        while more:
            c = ord(s[p]) - 48
            x |= (c & 0x1F) << (5 * k)
            more = bool(c & 0x20)
            p += 1
            k += 1
            if not more and (c & 0x10):
                x |= -1 << (5 * k)
        if len(counts) > 2:
            x += counts[-2]
        counts.append(x)
    return counts


def decode_rle(rle: dict) -> np.ndarray:
    """A COCO RLE (``counts`` list or compressed string, ``size`` [h, w]) → bool mask."""
    h, w = (int(v) for v in rle["size"])
    counts = rle["counts"]
    if isinstance(counts, str | bytes):
        counts = _rle_counts(counts.decode() if isinstance(counts, bytes) else counts)
    flat = np.zeros(h * w, bool)
    pos, val = 0, False
    for n in counts:
        flat[pos : pos + int(n)] = val
        pos += int(n)
        val = not val
    return flat.reshape(w, h).T  # column-major


def read_coco(labels: Path, images: Path, category: str | int | None = None) -> list[Truth]:
    """COCO instances JSON: every listed image is labelled (no annotation: no car)."""
    try:
        doc = json.loads(labels.read_text())
    except (json.JSONDecodeError, UnicodeDecodeError) as exc:
        raise ConfigError(f"the COCO file {labels} is not valid JSON ({exc}).") from exc
    if not isinstance(doc, dict) or "images" not in doc or "annotations" not in doc:
        raise ConfigError(
            f"{labels} is JSON but not COCO (no 'images' and 'annotations'); unknown label format."
        )
    cats = {c["id"]: str(c.get("name", c["id"])) for c in doc.get("categories", [])}
    keep = None
    if category is not None:
        keep = {i for i, n in cats.items() if n == str(category) or str(i) == str(category)}
        if not keep:
            raise ConfigError(
                f"perceval.coco_category={category!r} is not a category of {labels} "
                f"({sorted(cats.values())})."
            )
    index = _image_index(images)
    by_id: dict = {}
    for im in doc["images"]:
        fn = Path(str(im["file_name"]))
        path = images / fn if (images / fn).is_file() else index.get(fn.stem)
        if path is None:
            raise _missing_frame(labels, str(fn), images)
        by_id[im["id"]] = (Path(path), im)
    objects: dict = {k: [] for k in by_id}
    for a in doc["annotations"]:
        if a.get("iscrowd", 0) or (keep is not None and a.get("category_id") not in keep):
            continue
        if a["image_id"] not in by_id:
            raise ConfigError(
                f"{labels}: annotation {a.get('id')} names image_id {a['image_id']}, which is not in 'images'."
            )
        seg, rle = a.get("segmentation"), None
        polys: tuple[np.ndarray, ...] = ()
        if isinstance(seg, list) and seg:
            polys = tuple(np.asarray(s, float).reshape(-1, 2) for s in seg if len(s) >= 6)
        elif isinstance(seg, dict):
            rle = decode_rle(seg)
        if "bbox" in a:
            x, y, bw, bh = (float(v) for v in a["bbox"])
            box = np.array([x, y, x + bw, y + bh])
        elif polys:
            box = polygon_box(polys)
        else:
            raise ConfigError(
                f"{labels}: annotation {a.get('id')} has neither a bbox nor a segmentation."
            )
        objects[a["image_id"]].append((box, polys, rle))
    out = []
    for k, (path, _im) in by_id.items():
        obs = objects[k]
        if not obs:
            out.append(Truth(path, None))
            continue
        best = max(
            obs,
            key=lambda o: (
                sum(_poly_area(p) for p in o[1])
                if o[1]
                else (o[2].sum() if o[2] is not None else _area(o[0]))
            ),
        )
        out.append(Truth(path, best[0], best[1], rle=best[2]))
    return sorted(out, key=lambda t: t.image.name)


# ---- run folders -----------------------------------------------------------------------------


def read_run(run: Path) -> list[Truth]:
    """A run folder's own ground truth: masks/ (+ parts/), else labels/ (YOLO-seg), else boxes.csv."""
    from nser.core.io import read_json

    meta = read_json(run / "meta.json") if (run / "meta.json").is_file() else {}
    if meta.get("masks_from") == "yolo":
        raise ConfigError(
            f"the masks of {run} were predicted by a YOLO model when it was imported "
            "(ingest.yolo_weights), so they are not ground truth; label the frames and import "
            "them with ingest.labels, or give perceval.labels."
        )
    images = run / "images"
    frames = image_files(images) if images.is_dir() else []
    boxes = read_boxes(run / BOXES_CSV, images) if (run / BOXES_CSV).is_file() else []
    if (run / "masks").is_dir() and any((run / "masks").glob("*.png")):
        out = []
        for img in frames:
            m = run / "masks" / f"{img.stem}.png"
            if not m.is_file():
                continue
            mask = cv2.imread(str(m), cv2.IMREAD_UNCHANGED)
            if mask is None:
                raise ConfigError(f"ground-truth mask {m} cannot be read.")
            box = mask_box(mask > 0)
            out.append(Truth(img, box, (), m if box is not None else None, run / "parts" / m.name))
        have = {t.name for t in out}  # frames labelled with a box only (imported) come beside
        out = sorted(out + [b for b in boxes if b.name not in have], key=lambda t: t.image.name)
    elif (run / "labels").is_dir() and any((run / "labels").glob("*.txt")):
        out = read_yolo(run / "labels", images)
    elif boxes:
        out = boxes
    else:
        raise ConfigError(
            f"the run folder {run} holds no ground truth (masks/, labels/ or {BOXES_CSV}); give the "
            "labels with perceval.labels=PATH (YOLO folder, COCO JSON or a box CSV)."
        )
    views = run_views(run, meta)
    for t in out:
        t.run = run.name
        t.view = views.get(t.name)
    return out


def run_views(run: Path, meta: dict) -> dict[str, View]:
    """Each frame's :class:`View` (by image stem) from a run's intrinsics (meta.json) and its
    frame table's yaw and gimbal (the column, else meta's ``gimbal_deg``); empty where the run
    recorded no yaw (an imported video, a folder of images)."""
    from nser.data.runs import HEIGHT_COLUMNS, TABLE_FILES, YAW_COLUMNS, frame_name, read_table

    if "intrinsics" not in meta or not any((run / f).is_file() for f in TABLE_FILES):
        return {}
    table = read_table(run)
    yaw_col = next((k for k in YAW_COLUMNS if k in table.columns), None)
    if yaw_col is None or "frame" not in table.columns:
        return {}
    intr = Intrinsics.from_dict(meta["intrinsics"])
    gimbal = (
        table["gimbal_deg"].to_numpy(float)
        if "gimbal_deg" in table.columns
        else np.full(len(table), float(meta.get("gimbal_deg", np.nan)))
    )
    z_col = next((k for k in HEIGHT_COLUMNS if k in table.columns), None)
    nan = np.full(len(table), np.nan)
    heights = table[z_col].to_numpy(float) if z_col else nan
    cars = table["car_yaw"].to_numpy(float) if "car_yaw" in table.columns else nan
    views = {}
    frames = table["frame"].astype(int)
    for i, yaw, g, z, car in zip(
        frames, table[yaw_col].to_numpy(float), gimbal, heights, cars, strict=True
    ):
        if np.isfinite(yaw) and np.isfinite(g):
            h = float(z) if np.isfinite(z) else None
            nose = float(car) if np.isfinite(car) else None
            views[frame_name(int(i))] = View(intr, float(yaw), float(np.radians(g)), h, nose)
    return views


def detect_format(labels: Path) -> str:
    """The label format of a path (``yolo``, ``coco`` or ``boxes``), or a ConfigError."""
    if labels.is_file():
        if labels.suffix.lower() == ".json":
            return "coco"
        if labels.suffix.lower() == ".csv":
            return "boxes"
    elif labels.is_dir():
        if any(labels.glob("*.txt")):
            return _txt_format(labels)
        raise ConfigError(
            f"perceval.labels={str(labels)!r} is a folder without .txt label files; unknown label format."
        )
    raise ConfigError(
        f"perceval.labels={str(labels)!r} is of an unknown label format: give a folder of YOLO-seg "
        "or plain-box .txt files, a COCO .json or a box .csv (image,x1,y1,x2,y2)."
    )


def read_truth(
    source: str | Path,
    labels: str | Path | None = None,
    fmt: str = "auto",
    category: str | int | None = None,
    front_points: str | Path | None = None,
) -> list[Truth]:
    """The labelled frames of ``source`` (a run folder, a dataset root with runs/, or an image
    folder with ``labels``), with optional front points (CSV ``image,x,y`` in pixels)."""
    if fmt not in FORMATS:
        raise ConfigError(f"perceval.format={fmt!r} is not allowed; choose one of {list(FORMATS)}.")
    src = Path(source).expanduser()
    if not src.exists():
        raise ConfigError(f"perceval.source={str(source)!r} does not exist.")
    runs = (
        sorted(d for d in (src / "runs").iterdir() if (d / "meta.json").is_file())
        if (src / "runs").is_dir()
        else []
    )
    if labels is None:
        if (src / "meta.json").is_file():
            runs = [src]
        if not runs:
            raise ConfigError(
                f"perceval.source={str(src)!r} is not a run folder (meta.json) nor a dataset root "
                "(runs/), so it has no ground truth of its own; give perceval.labels=PATH."
            )
        truths = [t for r in runs for t in read_run(r)]
    else:
        lab = Path(labels).expanduser()
        if not lab.exists():
            raise ConfigError(f"perceval.labels={str(labels)!r} does not exist.")
        images = src / "images" if (src / "images").is_dir() else src
        kind = detect_format(lab) if fmt in ("auto", "run") else fmt
        if (kind == "coco" and not lab.is_file()) or (kind == "yolo" and lab.is_file()):
            raise ConfigError(
                f"perceval.format={fmt} does not fit perceval.labels={str(lab)!r}: YOLO labels are "
                "a folder of .txt files, COCO a .json file, plain boxes a .csv file or a folder."
            )
        if kind == "coco":
            truths = read_coco(lab, images, category)
        elif kind == "boxes":
            truths = read_boxes(lab, images)
        else:
            truths = read_yolo(lab, images)
    if front_points:
        fp = Path(front_points)
        if not fp.is_file():
            raise ConfigError(f"perceval.front_points={str(front_points)!r} does not exist.")
        table = pd.read_csv(fp)
        if missing := {"image", "x", "y"} - set(table.columns):
            raise ConfigError(f"front points {fp} lack the columns {sorted(missing)} (image,x,y).")
        points = {Path(str(r.image)).stem: (float(r.x), float(r.y)) for r in table.itertuples()}
        for t in truths:
            if t.name in points and not (t.part_path and t.part_path.is_file()):
                t.front = points[t.name]
    if not truths:
        raise ConfigError(
            f"no labelled frame in {src}{'' if labels is None else f' with labels {labels}'}."
        )
    return truths
