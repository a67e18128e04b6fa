"""``python -m nser.train experiment=<name>``: every training job of the framework.

- ``yolo_sim``: YOLO11n-seg through ultralytics on the twin's YOLO-seg export;
- ``splitter_sim``: the mask splitter (LightningModule) on twin part maps (and annotated frames);
- ``refiner_sim``: the mask refiner (LightningModule, not the paper's) on twin car masks;
- ``student_pretrain_sim`` / ``student_finetune_real``: the student on teacher labels.

Each writes its checkpoints and ``summary.json`` (metrics, paths) into the Hydra run folder;
the optimised metric is returned for sweepers (``objective``).
"""

from __future__ import annotations

import logging
from pathlib import Path
from typing import Any

from omegaconf import DictConfig

from nser.app.job import cli, to_container
from nser.core.errors import check_choice
from nser.core.resume import RESUME_FILE, check_folder, file_sha1, identify_files

log = logging.getLogger(__name__)

TASKS = ("yolo", "splitter", "refiner", "student")


# trainer keys that change how a training runs or reports, not what it learns: a resumed run may
# change them (more epochs, another progress display)
RESUME_FREE_TRAINER_KEYS = ("max_epochs", "progress_bar", "resume", "log_every_n_steps")


def train_material(c: dict) -> dict:
    """What a training folder's checkpoints depend on: the composed config (label tables,
    init checkpoints and weights by content) but the logger and the keys above."""
    m = {k: v for k, v in c.items() if k not in ("logger", "hydra", "hparams_search")}
    trainer = c.get("trainer") or {}
    m["trainer"] = {k: v for k, v in trainer.items() if k not in RESUME_FREE_TRAINER_KEYS}
    if isinstance(m.get("yolo"), dict):
        m["yolo"] = {k: v for k, v in m["yolo"].items() if k not in ("epochs", "resume")}
    root = (c.get("data") or {}).get("root")
    if root and (Path(str(root)) / "runs").is_dir():  # a dataset root: its runs by their meta
        m["data_runs"] = {
            r.name: file_sha1(r / "meta.json")
            for r in sorted((Path(str(root)) / "runs").iterdir())
            if (r / "meta.json").is_file()
        }
    return identify_files(m)


def run(cfg: DictConfig, out: Path) -> dict:
    c = to_container(cfg)
    task = str(c.get("task", ""))
    check_choice("task (set by experiment=...)", task, TASKS)
    # a training resumed from its folder's last checkpoint must be the same training; one that
    # starts over (trainer.resume=false, yolo.resume=false) records its configuration anew
    resume = (c.get("trainer") or {}).get("resume", True) and (c.get("yolo") or {}).get(
        "resume", True
    )
    if not resume:
        (out / RESUME_FILE).unlink(missing_ok=True)
    check_folder(
        out,
        "train",
        train_material(c),
        has_results=bool(resume)
        and (any(out.glob("checkpoints/*.ckpt")) or (out / "yolo/weights/last.pt").is_file()),
        hint="Write to another folder (hydra.run.dir=DIR; by default each training gets a new "
        "one), set trainer.resume=false to start over there, or delete it.",
    )
    if task == "yolo":
        from nser.training.tasks import train_yolo_task

        return train_yolo_task(c, out)
    if task == "splitter":
        from nser.training.tasks import train_splitter_task

        return train_splitter_task(c, out)
    if task == "refiner":
        from nser.training.tasks import train_refiner_task

        return train_refiner_task(c, out)
    from nser.training.tasks import train_student_task

    return train_student_task(c, out)


def main() -> Any:
    return cli("train", run)


if __name__ == "__main__":
    main()
