"""Offline environment: set before ultralytics / albumentations / wandb are imported.

Ultralytics tries to download a font (Arial.ttf) for its plots, checks for updates and may
auto-install missing packages; albumentations checks for updates. None of it is allowed here.
"""

from __future__ import annotations

import os
import shutil
from pathlib import Path

_DONE = False


def config_dir() -> Path:
    """Project-local ultralytics settings folder (writable, per user)."""
    root = os.environ.get("NSER_CACHE_DIR") or os.path.join(
        os.environ.get("XDG_CACHE_HOME", os.path.join(Path.home(), ".cache")), "nser"
    )
    return Path(root) / "ultralytics"


FONTS = ("Arial.ttf", "Arial.Unicode.ttf")  # the fonts ultralytics would download


def _install_font(cfg: Path) -> None:
    """Give ultralytics its fonts so it never downloads them (copies of matplotlib's DejaVu)."""
    try:
        import matplotlib

        src = Path(matplotlib.get_data_path()) / "fonts" / "ttf" / "DejaVuSans.ttf"
    except ImportError:  # a missing font only affects plots
        return
    for name in FONTS:
        target = cfg / name
        if target.exists() or not src.exists():
            continue
        tmp = target.with_suffix(f".tmp{os.getpid()}")
        shutil.copyfile(src, tmp)
        os.replace(tmp, target)


def ensure_offline() -> None:
    """Set the environment variables that keep every library offline (idempotent)."""
    global _DONE
    if _DONE:
        return
    cfg = config_dir()
    try:
        cfg.mkdir(parents=True, exist_ok=True)
    except OSError:
        cfg = Path(os.environ.get("TMPDIR", "/tmp")) / "nser-ultralytics"
        cfg.mkdir(parents=True, exist_ok=True)
    os.environ["YOLO_CONFIG_DIR"] = str(cfg)
    os.environ["YOLO_OFFLINE"] = "1"
    os.environ["YOLO_AUTOINSTALL"] = "false"
    os.environ["YOLO_VERBOSE"] = os.environ.get("YOLO_VERBOSE", "false")
    os.environ["NO_ALBUMENTATIONS_UPDATE"] = "1"
    os.environ["HF_HUB_OFFLINE"] = "1"
    if not os.environ.get("WANDB_API_KEY"):
        os.environ.setdefault("WANDB_MODE", "offline")
    os.environ.setdefault("WANDB_SILENT", "true")
    os.environ.setdefault("MPLBACKEND", "Agg")
    _install_font(cfg)
    _DONE = True


def disable_ultralytics_sync() -> None:
    """Turn off ultralytics' analytics/sync in its settings file (call after importing it)."""
    from ultralytics import settings

    if settings.get("sync", False):
        settings.update(sync=False)
