"""``python -m nser.ingest ingest.source=VIDEO_OR_FOLDER``: frames from outside the twin → a run.

A video file (anything OpenCV's FFmpeg reader opens: mp4, mov, avi, mkv...) or a folder of
images, with an optional calibration file, becomes ``<run dir>/runs/<name>`` in the project's run
format: every ``ingest.stride``-th frame, fitted to the project's resolution (``camera.width`` ×
``camera.height``; ``ingest.fit=crop|letterbox``), the intrinsics mapped the same way, the source
(path, SHA-256, fps, original size) in ``meta.json``. ``nser.annotate``, ``nser.label`` and
``nser.perceval`` read the run as they read twin runs. See :mod:`nser.data.ingest`.
"""

from __future__ import annotations

import logging
from pathlib import Path
from typing import Any

from omegaconf import DictConfig

from nser.app.job import cli, to_container
from nser.core.io import remove_stale_temporaries
from nser.data.ingest import import_source

log = logging.getLogger(__name__)


def run(cfg: DictConfig, out: Path) -> dict:
    c = to_container(cfg)
    runs_dir = out / "runs"
    runs_dir.mkdir(parents=True, exist_ok=True)
    if stale := remove_stale_temporaries(runs_dir):
        log.info("removed %d unfinished run folder(s) of an interrupted import", stale)
    i = c["ingest"]

    def make_segmenter():
        from nser.perception.yolo import YoloSegmenter

        return YoloSegmenter(str(i["yolo_weights"]), imgsz=int(i.get("yolo_imgsz", 640)))

    res = import_source(
        i, int(c["camera"]["width"]), int(c["camera"]["height"]), runs_dir, make_segmenter
    )
    log.info(
        "%s %d frames → %s", "kept" if res["skipped"] else "imported", res["frames"], res["run"]
    )
    return {**res, "runs_dir": str(runs_dir)}


def main() -> Any:
    return cli("ingest", run)


if __name__ == "__main__":
    main()
