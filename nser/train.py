"""``python -m nser.train experiment=<name>``: every training job of the framework.

- ``yolo_sim``: YOLO11n-seg through ultralytics on the twin's YOLO-seg export;
- ``splitter_sim``: the mask splitter (LightningModule) on twin part maps (and annotated frames);
- ``student_pretrain_sim`` / ``student_finetune_real``: the student on teacher labels.

Each writes its checkpoints and ``summary.json`` (metrics, paths) into the Hydra run folder;
the optimised metric is returned for sweepers (``objective``).
"""

from __future__ import annotations

import logging
from pathlib import Path
from typing import Any

from omegaconf import DictConfig

from nser.core.errors import check_choice
from nser.core.job import cli, to_container

log = logging.getLogger(__name__)

TASKS = ("yolo", "splitter", "student")


def run(cfg: DictConfig, out: Path) -> dict:
    c = to_container(cfg)
    task = str(c.get("task", ""))
    check_choice("task (set by experiment=...)", task, TASKS)
    if task == "yolo":
        from nser.training.tasks import train_yolo_task

        return train_yolo_task(c, out)
    if task == "splitter":
        from nser.training.tasks import train_splitter_task

        return train_splitter_task(c, out)
    from nser.training.tasks import train_student_task

    return train_student_task(c, out)


def main() -> Any:
    return cli("train", run)


if __name__ == "__main__":
    main()
