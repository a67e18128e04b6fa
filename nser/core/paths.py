"""Where nser lives: its Hydra configs (inside the package, or the checkout's ``conf/``) and the
commit of the source tree it runs from (provenance in every run folder)."""

from __future__ import annotations

import subprocess
from pathlib import Path


def find_conf_dir() -> Path:
    """The Hydra configs wherever nser is installed: ``nser/conf`` inside the package (a wheel or
    ``pip install .``: the repository's ``conf/`` is mapped there as package data), else the
    checkout's ``conf/`` beside the package (editable install, source tree)."""
    pkg = Path(__file__).resolve().parents[1]
    candidates = [pkg / "conf", pkg.parent / "conf"]
    for cand in candidates:
        if (cand / "train.yaml").is_file():
            return cand
    raise FileNotFoundError(
        f"nser's configs are missing (looked in {', '.join(map(str, candidates))}); reinstall the "
        "package (`pip install nser` or `pip install -e .` in a checkout)."
    )


CONF_DIR = str(find_conf_dir())


def git_commit() -> str | None:
    """The commit of the source tree, for provenance (None outside a git checkout)."""
    root = Path(__file__).resolve().parents[2]
    if not (root / ".git").exists():  # an installed wheel: no source tree to ask
        return None
    try:
        out = subprocess.run(
            ["git", "rev-parse", "HEAD"],
            cwd=root,
            capture_output=True,
            text=True,
            timeout=5,
        )
        return out.stdout.strip() if out.returncode == 0 else None
    except (OSError, subprocess.SubprocessError):
        return None
