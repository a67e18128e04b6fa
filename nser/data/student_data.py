"""Student training data: teacher-labelled frames, the paper's ×5 augmentation, the DataModule.

A *label table* is a CSV with one row per frame::

    image      path of the RGB frame (jpg/png); absolute, or relative to the table's folder
    run        id of the run the frame belongs to (train/val are split by run, never by frame)
    cmd_roll   the teacher's integer PCMD commands (roll, pitch, yaw) = paper (vx, vy, wz)
    cmd_pitch
    cmd_yaw
    valid      optional bool: rows with valid False are skipped (e.g. the teacher lost the car)
    yaw        optional: the drone's yaw (rad) at the frame, and
    car_heading  the heading of the car's nose (rad, the same yaw frame): the input of a student
               told the heading (``model.heading_input``; :func:`~nser.geometry.heading.heading_input`)

Preprocessing has one home, :func:`preprocess` (BGR→RGB is done when reading, then a resize to
224², ImageNet mean/std on RGB); the dataset and the flying student both use it. Labels are
normalised once into a new array (:func:`nser.data.normalization.normalize`), never in place.
"""

from __future__ import annotations

import logging
import os
from collections.abc import Mapping, Sequence
from pathlib import Path

import albumentations as A
import cv2
import lightning as L
import numpy as np
import pandas as pd
import torch
from torch.utils.data import DataLoader, Dataset, get_worker_info

from nser.core.errors import ConfigError, DataError
from nser.data.normalization import CommandBounds, normalize, resolve_bounds
from nser.geometry.heading import HEADING_MIRROR, heading_input

log = logging.getLogger(__name__)

IMAGE_SIZE = 224
IMAGENET_MEAN = np.array([0.485, 0.456, 0.406], dtype=np.float32)  # RGB order
IMAGENET_STD = np.array([0.229, 0.224, 0.225], dtype=np.float32)
CMD_COLUMNS = ("cmd_roll", "cmd_pitch", "cmd_yaw")
# A left-right mirrored frame asks for the mirrored command: lateral (roll) and yaw change sign,
# forward (pitch) does not (the reduced IBVS law is equivariant under u → W−1−u when the goal
# keypoints are symmetric about the image's vertical centre line, as the twin's are).
MIRROR_SIGNS = np.array([-1.0, 1.0, -1.0])
REQUIRED_COLUMNS = ("image", "run", *CMD_COLUMNS)
HEADING_COLUMNS = ("yaw", "car_heading")
_TRUE = {"true", "1", "yes", "y", "t"}
_FALSE = {"false", "0", "no", "n", "f", ""}


# --- preprocessing (shared by training and flight) --------------------------------------------
def read_rgb(path: str | os.PathLike) -> np.ndarray:
    """Read an image file as RGB uint8 (H, W, 3); OpenCV reads BGR, so convert here, once."""
    bgr = cv2.imread(str(path), cv2.IMREAD_COLOR)
    if bgr is None:
        raise DataError(
            f"cannot read image {path}: it is missing or not an image. Regenerate or relabel "
            "the run it belongs to, or drop its row from the label table."
        )
    return cv2.cvtColor(bgr, cv2.COLOR_BGR2RGB)


def _check_rgb(rgb: np.ndarray) -> np.ndarray:
    if not (isinstance(rgb, np.ndarray) and rgb.ndim == 3 and rgb.shape[2] == 3):
        shape = getattr(rgb, "shape", None)
        raise ValueError(f"expected an RGB image of shape (H, W, 3); got shape {shape}")
    if rgb.dtype != np.uint8:
        raise ValueError(f"expected a uint8 RGB image (0..255); got dtype {rgb.dtype}")
    return rgb


def resize_rgb(rgb: np.ndarray, size: int = IMAGE_SIZE) -> np.ndarray:
    """Resize to size×size (aspect not kept, as in the paper: the commands, not the shape, matter)."""
    rgb = _check_rgb(rgb)
    if rgb.shape[:2] == (size, size):
        return rgb
    shrink = rgb.shape[0] > size and rgb.shape[1] > size
    return cv2.resize(
        rgb, (size, size), interpolation=cv2.INTER_AREA if shrink else cv2.INTER_LINEAR
    )


def to_tensor(rgb: np.ndarray) -> torch.Tensor:
    """RGB uint8 (H, W, 3) → float32 (3, H, W), ImageNet-normalised (statistics of RGB, not BGR)."""
    x = (_check_rgb(rgb).astype(np.float32) / 255.0 - IMAGENET_MEAN) / IMAGENET_STD
    return torch.from_numpy(np.ascontiguousarray(x.transpose(2, 0, 1)))


def preprocess(rgb: np.ndarray, size: int = IMAGE_SIZE) -> torch.Tensor:
    """An RGB uint8 frame of any size → the student's input tensor (3, size, size)."""
    return to_tensor(resize_rgb(rgb, size))


def build_augmentation(seed: int | None = None) -> A.Compose:
    """The paper's augmentation of the 4 extra copies: saturation, brightness, salt-and-pepper.

    Every transform is always applied with a random strength, so an augmented copy always
    differs from the original. Hue moves by a few degrees at most: the car's colours (its red
    front bar) carry its orientation. Geometry is never changed (the label would change too).
    """
    return A.Compose(
        [
            A.HueSaturationValue(hue_shift_limit=5, sat_shift_limit=40, val_shift_limit=0, p=1.0),
            A.RandomBrightnessContrast(brightness_limit=0.25, contrast_limit=0.15, p=1.0),
            A.SaltAndPepper(amount=(0.005, 0.03), p=1.0),
        ],
        seed=seed,
    )


# --- label tables -----------------------------------------------------------------------------
def _parse_valid(col: pd.Series, path: Path) -> pd.Series:
    if col.dtype == bool:
        return col
    text = col.astype(str).str.strip().str.lower()
    bad = ~text.isin(_TRUE | _FALSE)
    if bad.any():
        raise DataError(
            f"label table {path}: column 'valid' holds {col[bad].iloc[0]!r}, which is not a bool "
            "(use True/False or 1/0)."
        )
    return text.isin(_TRUE)


def read_label_table(path: str | os.PathLike, heading: bool = False) -> pd.DataFrame:
    """One label table, checked: required columns, finite commands, existing image files.

    Returns columns ``image`` (absolute path), ``run`` (str), ``cmd_roll/pitch/yaw`` (float) and
    ``table`` (the source file), with invalid rows dropped; with ``heading`` also ``yaw`` and
    ``car_heading`` (float, finite on every row).
    """
    path = Path(path)
    if not path.is_file():
        raise DataError(
            f"label table {path} does not exist. Run the labelling job (nser.label) to write it, "
            "or fix the path in data.label_tables."
        )
    try:
        df = pd.read_csv(path)
    except (pd.errors.ParserError, pd.errors.EmptyDataError, UnicodeDecodeError) as e:
        raise DataError(f"label table {path} is not a readable CSV file: {e}") from e
    for col in REQUIRED_COLUMNS:
        if col not in df.columns:
            raise DataError(
                f"label table {path} has no column {col!r}; a label table needs the columns "
                f"{list(REQUIRED_COLUMNS)} (and optionally 'valid'). It has {list(df.columns)}."
            )
    if "valid" in df.columns:
        df = df[_parse_valid(df["valid"], path).to_numpy()]
    df = df.reset_index(drop=True)
    cmds = df[list(CMD_COLUMNS)].apply(pd.to_numeric, errors="coerce")
    bad = _non_finite_rows(cmds.to_numpy(dtype=np.float64))
    if bad.any():
        row = int(np.flatnonzero(bad)[0])
        raise DataError(
            f"label table {path}: {int(bad.sum())} valid row(s) have a missing or non-numeric "
            f"command (first: row {row}, {df.loc[row, list(CMD_COLUMNS)].to_dict()}). Mark them "
            "valid=False or relabel the run."
        )
    extra = _heading_columns(df, path) if heading else {}
    root = path.resolve().parent
    images = [str(p if os.path.isabs(p) else root / p) for p in df["image"].astype(str)]
    missing = [p for p in images if not os.path.isfile(p)]
    if missing:
        raise DataError(
            f"label table {path}: {len(missing)} image file(s) in column 'image' do not exist "
            f"(first: {missing[0]}). Regenerate the runs or fix the paths."
        )
    return pd.DataFrame(
        {
            "image": images,
            "run": df["run"].astype(str).to_numpy(),
            **{c: cmds[c].to_numpy(dtype=np.float64) for c in CMD_COLUMNS},
            **extra,
            "table": str(path),
        }
    )


def _non_finite_rows(values: np.ndarray) -> np.ndarray:
    """Rows (bool mask) of a 2-D array with a missing or non-finite value."""
    return ~np.isfinite(values).all(axis=1)


def _heading_columns(df: pd.DataFrame, path: Path) -> dict[str, np.ndarray]:
    """The ``yaw`` and ``car_heading`` columns of a table for a heading-told student, checked."""
    missing = [c for c in HEADING_COLUMNS if c not in df.columns]
    if missing:
        raise DataError(
            f"label table {path} has no column(s) {missing}: a student told the heading "
            "(model.heading_input=true) needs the drone's yaw and the car's heading on every "
            "frame. Label the runs again with `python -m nser.label` (it writes both where the "
            "run records the yaw and the goal gives a heading; for real runs give "
            "goal.heading_deg), or train with model.heading_input=false."
        )
    vals = df[list(HEADING_COLUMNS)].apply(pd.to_numeric, errors="coerce").to_numpy(np.float64)
    bad = _non_finite_rows(vals)
    if bad.any():
        row = int(np.flatnonzero(bad)[0])
        raise DataError(
            f"label table {path}: {int(bad.sum())} valid row(s) have no finite yaw or "
            f"car_heading (first: row {row}, run {df.loc[row, 'run']!r}). A real run needs the "
            "car's heading: label it with goal.heading_deg=<the compass heading of its nose>."
        )
    return {c: vals[:, i] for i, c in enumerate(HEADING_COLUMNS)}


def load_label_tables(
    paths: Sequence[str | os.PathLike] | str | os.PathLike, heading: bool = False
) -> pd.DataFrame:
    """Several label tables concatenated (see :func:`read_label_table`); at least one frame."""
    if isinstance(paths, (str, os.PathLike)):
        paths = [paths]
    paths = list(paths)
    if not paths:
        raise ConfigError("data.label_tables is empty; give at least one label table (CSV).")
    df = pd.concat([read_label_table(p, heading) for p in paths], ignore_index=True)
    if len(df) == 0:
        raise DataError(f"the label tables {[str(p) for p in paths]} hold no valid frame.")
    return df


def split_by_run(
    df: pd.DataFrame, val_fraction: float, seed: int = 0
) -> tuple[pd.DataFrame, pd.DataFrame]:
    """Train/val split by run: all frames of a run go to one side (consecutive frames of a run
    are nearly identical, a frame split would leak them into validation).

    ``round(val_fraction · runs)`` runs (at least 1 when val_fraction > 0) are drawn with
    ``seed`` for validation; at least one run stays for training.
    """
    if not (0.0 <= float(val_fraction) < 1.0):
        raise ConfigError(f"data.val_fraction={val_fraction!r} must lie in [0, 1).")
    runs = np.array(sorted(df["run"].astype(str).unique()))
    if val_fraction == 0:
        return df.reset_index(drop=True), df.iloc[:0].reset_index(drop=True)
    if len(runs) < 2:
        raise DataError(
            f"cannot split {len(runs)} run(s) into train and validation by run; record more runs, "
            "give validation tables (data.val_label_tables) or set data.val_fraction=0."
        )
    n_val = min(max(1, round(val_fraction * len(runs))), len(runs) - 1)
    val_runs = set(np.random.default_rng(seed).permutation(runs)[:n_val])
    is_val = df["run"].astype(str).isin(val_runs).to_numpy()
    return df[~is_val].reset_index(drop=True), df[is_val].reset_index(drop=True)


# --- dataset ----------------------------------------------------------------------------------
class StudentDataset(Dataset):
    """Frames and normalised commands; with ``copies=k`` each frame appears k+1 times.

    Index ``i`` → frame ``i // (k+1)``, copy ``i % (k+1)``: copy 0 is the original frame, copies
    1..k are augmented (:func:`build_augmentation`), re-drawn at every fetch so each epoch sees
    new ones (the paper's ×5 with k=4). Items are ``(image (3,S,S) float32, label (3,) float32
    in [−1, 1], cmd (3,) float32 teacher PCMD)``, and with ``heading`` a fourth, the
    :func:`heading_input` (2,) float32. With ``hflip=p`` every item is, with
    probability p (re-drawn at every fetch), mirrored left-right with its command mirrored
    (:data:`MIRROR_SIGNS`); a mirrored item's ``cmd`` is the mirrored command, its heading the
    mirrored heading.
    """

    def __init__(
        self,
        table: pd.DataFrame,
        bounds: CommandBounds,
        copies: int = 0,
        image_size: int = IMAGE_SIZE,
        seed: int | None = None,
        hflip: float = 0.0,
        heading: bool = False,
    ) -> None:
        if not (isinstance(copies, (int, np.integer)) and copies >= 0):
            raise ConfigError(f"data.copies={copies!r} must be an integer >= 0.")
        _check_hflip(hflip)
        self.images: list[str] = table["image"].astype(str).tolist()
        self.runs: list[str] = table["run"].astype(str).tolist()
        self.cmds = table[list(CMD_COLUMNS)].to_numpy(dtype=np.float64).copy()
        self.cmds.setflags(write=False)
        self.bounds = bounds
        self.labels = normalize(self.cmds, bounds).astype(np.float32)  # a new array
        self.labels.setflags(write=False)
        self.copies = int(copies)
        self.image_size = int(image_size)
        self.augment = build_augmentation(seed) if self.copies > 0 else None
        self.hflip = float(hflip)
        self.rng = np.random.default_rng(seed)
        self.mirror_labels = normalize(self.cmds * MIRROR_SIGNS, bounds).astype(np.float32)
        self.headings = (
            heading_input(table["yaw"].to_numpy(), table["car_heading"].to_numpy())
            if heading
            else None
        )
        seen = np.concatenate([self.cmds, self.cmds * MIRROR_SIGNS]) if self.hflip else self.cmds
        outside = int(((seen < bounds.lo) | (seen > bounds.hi)).any(axis=1).sum())
        if outside:
            log.warning(
                "%d of %d frames (mirrored ones included) have commands outside the label bounds "
                "%s; their labels are clipped to [-1, 1]. Use bounds='computed' to cover them.",
                outside,
                len(seen),
                bounds,
            )

    @property
    def n_frames(self) -> int:
        return len(self.images)

    def __len__(self) -> int:
        return self.n_frames * (self.copies + 1)

    def frame_and_copy(self, index: int) -> tuple[int, int]:
        if not 0 <= index < len(self):
            raise IndexError(f"index {index} out of range for {len(self)} items")
        return divmod(index, self.copies + 1)

    def reseed(self, seed: int) -> None:
        """Reseed the augmentation (per DataLoader worker: forked workers share its state)."""
        if self.augment is not None:
            self.augment.set_random_seed(int(seed) % 2**32)
        self.rng = np.random.default_rng(int(seed) % 2**32)

    def image(self, index: int) -> np.ndarray:
        """The resized RGB uint8 image of item ``index`` (augmented for copies ≥ 1)."""
        frame, copy = self.frame_and_copy(index)
        rgb = resize_rgb(read_rgb(self.images[frame]), self.image_size)
        if copy > 0:
            rgb = self.augment(image=rgb)["image"]
        return rgb

    def __getitem__(self, index: int) -> tuple[torch.Tensor, ...]:
        frame = self.frame_and_copy(index)[0]
        rgb, label, cmd = self.image(index), self.labels[frame], self.cmds[frame]
        head = None if self.headings is None else self.headings[frame]
        if self.hflip and self.rng.random() < self.hflip:
            rgb, label, cmd = rgb[:, ::-1], self.mirror_labels[frame], cmd * MIRROR_SIGNS
            head = None if head is None else head * HEADING_MIRROR
        item = (
            to_tensor(np.ascontiguousarray(rgb)),
            torch.tensor(label, dtype=torch.float32),
            torch.tensor(cmd, dtype=torch.float32),
        )
        return item if head is None else (*item, torch.from_numpy(np.array(head, np.float32)))


def _check_hflip(hflip: float) -> None:
    if not (isinstance(hflip, (int, float)) and 0.0 <= hflip <= 1.0):
        raise ConfigError(f"data.hflip={hflip!r} must be a probability in [0, 1] (0 = off).")


def _worker_init(worker_id: int) -> None:
    """Give each DataLoader worker its own augmentation stream (torch draws a new base seed
    every epoch for non-persistent workers, so epochs differ too)."""
    info = get_worker_info()
    if info is not None and isinstance(info.dataset, StudentDataset):
        info.dataset.reseed(info.seed)
    np.random.seed(torch.initial_seed() % 2**32)


# --- DataModule -------------------------------------------------------------------------------
class StudentDataModule(L.LightningDataModule):
    """Label tables → train/val StudentDatasets (split by run) → DataLoaders.

    ``bounds``: a CommandBounds, a ``{"lo", "hi"}`` mapping, a preset (``sim``/``real``, paper
    Table 1) or ``computed`` (min/max over every loaded frame, train and val). Pass
    ``dm.bounds.to_dict()`` to :class:`nser.models.student.StudentModule` so its checkpoint
    de-normalises with the same bounds. ``val_label_tables``, when given, are the validation set
    (e.g. the paper's 45° flights) instead of a split of ``label_tables``.
    """

    def __init__(
        self,
        label_tables: Sequence[str | os.PathLike] | str,
        bounds: CommandBounds | Mapping | str = "sim",
        val_fraction: float = 0.1,
        batch_size: int = 64,
        num_workers: int = 2,
        copies: int = 4,
        seed: int = 0,
        image_size: int = IMAGE_SIZE,
        val_label_tables: Sequence[str | os.PathLike] | None = None,
        pin_memory: bool = False,
        hflip: float = 0.0,
        heading: bool = False,
    ) -> None:
        super().__init__()
        if isinstance(label_tables, (str, os.PathLike)):
            label_tables = [label_tables]
        label_tables = [str(p) for p in label_tables]
        val_label_tables = [str(p) for p in val_label_tables] if val_label_tables else None
        if isinstance(bounds, CommandBounds):
            bounds = bounds.to_dict()
        elif isinstance(bounds, Mapping):
            bounds = {k: [float(v) for v in bounds[k]] for k in ("lo", "hi") if k in bounds}
        for key, value, lo in (("batch_size", batch_size, 1), ("num_workers", num_workers, 0)):
            if not (isinstance(value, int) and value >= lo):
                raise ConfigError(f"data.{key}={value!r} must be an integer >= {lo}.")
        if not (isinstance(image_size, int) and image_size >= 32):
            raise ConfigError(f"data.image_size={image_size!r} must be an integer >= 32.")
        if not (isinstance(copies, int) and copies >= 0):
            raise ConfigError(f"data.copies={copies!r} must be an integer >= 0.")
        _check_hflip(hflip)
        self.save_hyperparameters()
        self._tables: tuple[pd.DataFrame, pd.DataFrame] | None = None
        self._bounds: CommandBounds | None = None
        self.train_set: StudentDataset | None = None
        self.val_set: StudentDataset | None = None

    def _load(self) -> tuple[pd.DataFrame, pd.DataFrame]:
        if self._tables is None:
            hp = self.hparams
            head = bool(hp.get("heading", False))
            df = load_label_tables(hp.label_tables, head)
            if hp.val_label_tables:
                self._tables = (df, load_label_tables(hp.val_label_tables, head))
            else:
                self._tables = split_by_run(df, hp.val_fraction, hp.seed)
        return self._tables

    @property
    def train_table(self) -> pd.DataFrame:
        return self._load()[0]

    @property
    def val_table(self) -> pd.DataFrame:
        return self._load()[1]

    @property
    def bounds(self) -> CommandBounds:
        """The label bounds (loads the tables when ``computed``)."""
        if self._bounds is None:
            spec = self.hparams.bounds
            cmds = None
            if spec == "computed":
                train, val = self._load()
                cmds = pd.concat([train, val])[list(CMD_COLUMNS)].to_numpy()
                if self.hparams.hflip:  # mirrored labels must lie inside the bounds too
                    cmds = np.concatenate([cmds, cmds * MIRROR_SIGNS])
            self._bounds = resolve_bounds(spec, cmds)
        return self._bounds

    def setup(self, stage: str | None = None) -> None:
        if self.train_set is not None:
            return
        hp = self.hparams
        train, val = self._load()
        head = bool(hp.get("heading", False))
        self.train_set = StudentDataset(
            train, self.bounds, hp.copies, hp.image_size, hp.seed, hflip=hp.hflip, heading=head
        )
        self.val_set = StudentDataset(val, self.bounds, 0, hp.image_size, heading=head)
        log.info("student data: %s", self.describe())

    def describe(self) -> dict:
        """Sizes and bounds, for a job's summary."""
        train, val = self._load()
        return {
            "train_frames": len(train),
            "val_frames": len(val),
            "train_runs": int(train["run"].nunique()),
            "val_runs": int(val["run"].nunique()),
            "train_run_ids": sorted(map(str, train["run"].unique())),
            "val_run_ids": sorted(map(str, val["run"].unique())),
            "copies": self.hparams.copies,
            "hflip": self.hparams.hflip,
            "train_items_per_epoch": len(train) * (self.hparams.copies + 1),
            "bounds": self.bounds.to_dict(),
        }

    def _loader(self, ds: StudentDataset, train: bool) -> DataLoader:
        hp = self.hparams
        return DataLoader(
            ds,
            batch_size=hp.batch_size,
            shuffle=train,
            num_workers=hp.num_workers,
            worker_init_fn=_worker_init,
            persistent_workers=hp.num_workers > 0,
            pin_memory=hp.pin_memory,
            generator=torch.Generator().manual_seed(int(hp.seed)) if train else None,
        )

    def train_dataloader(self) -> DataLoader:
        self.setup("fit")
        return self._loader(self.train_set, train=True)

    def val_dataloader(self) -> DataLoader:
        self.setup("validate")
        return self._loader(self.val_set, train=False)

    def test_dataloader(self) -> DataLoader:
        return self.val_dataloader()
