"""Offline environment: set before ultralytics / albumentations / wandb are imported.

Ultralytics tries to download a font (Arial.ttf) for its plots, checks for updates and may
auto-install missing packages; albumentations checks for updates. None of it is allowed here.
"""

from __future__ import annotations

import configparser
import netrc
import os
import shutil
from pathlib import Path

_DONE = False
WANDB_MODE_SET_HERE = False  # True when ensure_offline() chose WANDB_MODE (not the user)


def cache_root() -> Path:
    """The project's writable cache (``$NSER_CACHE_DIR``, else ``$XDG_CACHE_HOME/nser``)."""
    return Path(
        os.environ.get("NSER_CACHE_DIR")
        or os.path.join(
            os.environ.get("XDG_CACHE_HOME", os.path.join(Path.home(), ".cache")), "nser"
        )
    )


def config_dir() -> Path:
    """Project-local ultralytics settings folder (writable, per user)."""
    return cache_root() / "ultralytics"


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


def wandb_credentials() -> str | None:
    """Where wandb's API key would come from, without reading it out or using the network: the
    ``WANDB_API_KEY`` variable, a netrc entry for the wandb host (``wandb login`` writes
    ``~/.netrc``; ``NETRC`` names another file), or an ``api_key`` in a wandb settings file
    (``$WANDB_CONFIG_DIR/settings`` or ``~/.config/wandb/settings``). None: no credentials."""
    if os.environ.get("WANDB_API_KEY"):
        return "WANDB_API_KEY"
    base = os.environ.get("WANDB_BASE_URL", "https://api.wandb.ai")
    host = base.split("//")[-1].split("/")[0].split(":")[0]
    rc = Path(os.environ.get("NETRC") or Path.home() / ".netrc").expanduser()
    try:
        if rc.is_file() and netrc.netrc(str(rc)).authenticators(host) is not None:
            return f"{rc} ({host})"
    except (OSError, netrc.NetrcParseError):
        pass
    cfg_dir = os.environ.get("WANDB_CONFIG_DIR") or Path.home() / ".config" / "wandb"
    for settings in (Path(cfg_dir) / "settings", Path.cwd() / "wandb" / "settings"):
        parser = configparser.ConfigParser()
        try:
            parser.read(settings)
        except (OSError, configparser.Error):
            continue
        if parser.has_option("default", "api_key") and parser.get("default", "api_key").strip():
            return str(settings)
    return None


def default_wandb_mode() -> None:
    """``WANDB_MODE=offline`` unless the user chose a mode or has wandb credentials
    (``logger.wandb.mode=auto`` looks again when a run starts: nser.training.tracking)."""
    global WANDB_MODE_SET_HERE
    WANDB_MODE_SET_HERE = False
    if "WANDB_MODE" not in os.environ and wandb_credentials() is None:
        os.environ["WANDB_MODE"] = "offline"
        WANDB_MODE_SET_HERE = True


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
    default_wandb_mode()
    os.environ.setdefault("WANDB_SILENT", "true")
    os.environ.setdefault("MPLBACKEND", "Agg")
    _install_font(cfg)
    _DONE = True


def disable_ultralytics_sync() -> None:
    """Turn off ultralytics' analytics/sync in its settings file (call after importing it)."""
    from ultralytics import settings

    if settings.get("sync", False):
        settings.update(sync=False)
