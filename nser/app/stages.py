"""The stages of the main pipeline (``python -m nser.pipeline``) and how they are cached.

Each stage is one of the project's jobs run as a subprocess — exactly the command a user would
type — with overrides built from the outputs of the stages it needs. A stage's folder is
``<root>/<stage>-<hash>``, the hash covering its job and every override (upstream folders are
overrides, so a changed upstream changes every stage downstream). A stage whose folder holds a
``summary.json`` with status ``ok`` is cached; an interrupted one is re-run into the same folder,
where the job resumes (generation, labelling and evaluation skip finished runs and flights;
training continues from ``last.ckpt``).
"""

from __future__ import annotations

import hashlib
import json
import logging
import os
import subprocess
import sys
import time
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from nser.core.errors import ConfigError, NserError
from nser.core.io import read_json

log = logging.getLogger(__name__)

Outputs = Mapping[str, Mapping[str, Any]]  # stage name → its summary.json (plus "dir")


@dataclass(frozen=True)
class Stage:
    """One step: ``job`` (``python -m nser.<job>``) with ``args(outputs)`` as overrides."""

    name: str
    job: str
    needs: tuple[str, ...]
    args: Callable[[Outputs], list[str]]
    what: str
    # an optional stage: None when it can run here, else why not (it and what needs it are left out)
    unavailable: Callable[[], str | None] | None = None


def _dir(o: Outputs, stage: str) -> str:
    return str(o[stage]["dir"])


def _best(o: Outputs, stage: str) -> str:
    return str(o[stage]["best_checkpoint"])


def _no_bpy() -> str | None:
    from nser.render.blender import has_bpy

    return None if has_bpy() else "Blender's bpy is not installed (docs/second_renderer.md)"


def _labels(o: Outputs) -> list[str]:
    """The sim labels the student was trained on: the teacher flights' and the DAgger rounds'."""
    return [str(f) for f in o["dagger"]["labels"]]


def _eval_student(o: Outputs, student: str, sim: str) -> list[str]:
    return [f"sim={sim}", "controller=student", f"ckpt={_best(o, student)}"]


STAGES: tuple[Stage, ...] = (
    Stage(
        "generate", "generate", (), lambda o: [], "perception data: twin runs with masks and parts"
    ),
    Stage(
        "train_yolo",
        "train",
        ("generate",),
        lambda o: ["experiment=yolo_sim", f"data.root={_dir(o, 'generate')}"],
        "YOLO11n-seg on the twin's YOLO-seg export",
    ),
    Stage(
        "train_splitter",
        "train",
        ("generate",),
        lambda o: ["experiment=splitter_sim", f"data.root={_dir(o, 'generate')}"],
        "the mask splitter on the twin's part maps",
    ),
    Stage(
        "goal",
        "fly",
        (),
        lambda o: ["fly.capture_only=true"],
        "goal features: keypoints seen from the goal pose (goal.json)",
    ),
    Stage(
        "teacher_flights",
        "generate",
        (),
        lambda o: ["controller=teacher"],
        "teacher flights from the 8 poses: frames + the teacher's commands",
    ),
    Stage(
        "label",
        "label",
        ("teacher_flights", "goal"),
        lambda o: [
            f"label.source={_dir(o, 'teacher_flights')}",
            f"goal.file={_dir(o, 'goal')}/goal.json",
        ],
        "teacher labels and the command-bounds table",
    ),
    Stage(
        "train_student",
        "train",
        ("label",),
        lambda o: [
            "experiment=student_pretrain_sim",
            f"data.labels=[{_dir(o, 'label')}/labels.csv]",
        ],
        "the student pretrained on teacher labels (sim)",
    ),
    Stage(
        "dagger",
        "dagger",
        ("train_student", "label", "goal"),
        lambda o: [
            f"dagger.student={_best(o, 'train_student')}",
            f"dagger.labels=[{_dir(o, 'label')}/labels.csv]",
            f"dagger.goal_file={_dir(o, 'goal')}/goal.json",
        ],
        "DAgger rounds: the student flies, the teacher labels, the student retrained (0 rounds: as trained)",
    ),
    Stage(
        "shifted_flights",
        "generate",
        (),
        lambda o: ["controller=teacher", "sim=twin_shifted"],
        "teacher flights in the shifted twin (the stand-in for real flights)",
    ),
    Stage(
        "label_shifted",
        "label",
        ("shifted_flights",),
        lambda o: ["sim=twin_shifted", f"label.source={_dir(o, 'shifted_flights')}"],
        "teacher labels of the shifted flights",
    ),
    Stage(
        "finetune",
        "train",
        ("dagger", "label_shifted"),
        lambda o: [
            "experiment=student_finetune_real",
            # the shifted labels plus the sim ones the student was trained on (rehearsal: on
            # the shifted ones alone it forgot how to leave the front poses; README)
            f"data.labels=[{','.join([_dir(o, 'label_shifted') + '/labels.csv', *_labels(o)])}]",
            f"init_checkpoint={_best(o, 'dagger')}",
        ],
        "the student fine-tuned on the shifted domain (with the sim labels rehearsed)",
    ),
    Stage(
        "eval_teacher_oracle",
        "evaluate",
        ("goal",),
        lambda o: [f"goal.file={_dir(o, 'goal')}/goal.json"],
        "8-pose suite: the teacher on exact perception",
    ),
    Stage(
        "eval_teacher_learned",
        "evaluate",
        ("train_yolo", "train_splitter"),
        lambda o: [
            "perception=learned",
            f"perception.yolo_weights={o['train_yolo']['weights']}",
            f"perception.splitter_checkpoint={_best(o, 'train_splitter')}",
            f"perception.imgsz={o['train_yolo'].get('imgsz', 320)}",
        ],
        "8-pose suite: the paper's teacher (YOLO + splitter + IBVS)",
    ),
    Stage(
        "eval_student",
        "evaluate",
        ("dagger",),
        lambda o: _eval_student(o, "dagger", "twin"),
        "8-pose suite: the student (sim)",
    ),
    Stage(
        "eval_shifted_zero_shot",
        "evaluate",
        ("dagger",),
        lambda o: _eval_student(o, "dagger", "twin_shifted"),
        "8-pose suite in the shifted twin: the sim student, zero-shot",
    ),
    Stage(
        "eval_shifted_finetuned",
        "evaluate",
        ("finetune",),
        lambda o: _eval_student(o, "finetune", "twin_shifted"),
        "8-pose suite in the shifted twin: the fine-tuned student",
    ),
    Stage(
        "benchmark",
        "benchmark",
        (),
        lambda o: [],
        "latency of the teacher paths and the students (paper Table 4; timing-only networks)",
    ),
    Stage(
        "render_heldout",
        "render_heldout",
        (),
        lambda o: [],
        "held-out frames of the twin's scene rendered by Blender Cycles (optional: needs bpy)",
        unavailable=_no_bpy,
    ),
    Stage(
        "eval_heldout",
        "perceval",
        ("train_yolo", "train_splitter", "render_heldout"),
        lambda o: [
            f"perceval.source={o['render_heldout']['run_dir']}",
            f"perception.yolo_weights={o['train_yolo']['weights']}",
            f"perception.splitter_checkpoint={_best(o, 'train_splitter')}",
            f"perception.imgsz={o['train_yolo'].get('imgsz', 320)}",
        ],
        "the teacher's perception (YOLO + splitter) on the held-out Blender frames",
    ),
)
STAGE_NAMES = tuple(s.name for s in STAGES)
BY_NAME = {s.name: s for s in STAGES}


def closure(selected: Sequence[str]) -> list[str]:
    """The selected stages and everything they need, in pipeline order."""
    for name in selected:
        if name not in BY_NAME:
            raise ConfigError(
                f"pipeline.stages has an unknown stage {name!r}; stages: {', '.join(STAGE_NAMES)}."
            )
    want: set[str] = set()
    todo = list(selected)
    while todo:
        n = todo.pop()
        if n not in want:
            want.add(n)
            todo.extend(BY_NAME[n].needs)
    return [n for n in STAGE_NAMES if n in want]


def unavailable(names: Sequence[str]) -> dict[str, str]:
    """The optional stages among ``names`` that cannot run here, and the stages that need them
    (stage → why), so that ``all`` runs everything this machine can run."""
    out: dict[str, str] = {}
    for n in names:  # pipeline order: what a stage needs comes before it
        stage = BY_NAME[n]
        why = stage.unavailable() if stage.unavailable is not None else None
        needs = [m for m in stage.needs if m in out]
        if why or needs:
            out[n] = why or f"needs {', '.join(needs)}"
    return out


# jobs that pass their overrides on to other jobs (``nser.dagger`` runs generate, label and
# train): their hash also covers the nodes of those jobs that a preset sets
FORWARDS_TO: dict[str, tuple[str, ...]] = {"dagger": ("generate", "label")}


def _compose(job: str, args: Sequence[str]) -> Any:
    """The job's configuration as Hydra composes it from ``conf/`` and ``args`` (a DictConfig,
    without the ``hydra`` node; unresolved).

    Works inside a running Hydra app (the pipeline is one): Hydra's global state is set aside
    for the compose and put back after it."""
    from hydra import compose, initialize_config_dir
    from hydra.core.global_hydra import GlobalHydra
    from hydra.core.hydra_config import HydraConfig

    from nser.app.job import CONF_DIR

    saved = HydraConfig.instance().cfg  # compose() must not disturb the running job
    gh = GlobalHydra.instance()
    saved_hydra = gh.hydra
    gh.clear()
    try:
        with initialize_config_dir(str(Path(CONF_DIR).resolve()), version_base="1.3"):
            return compose(config_name=job, overrides=list(args))
    finally:
        GlobalHydra.instance().hydra = saved_hydra
        HydraConfig.instance().cfg = saved


def resolved_config(job: str, args: Sequence[str]) -> dict[str, Any] | None:
    """The job's configuration as Hydra composes it from ``conf/`` and ``args`` (resolved,
    without the ``hydra`` node), or None when it does not compose (the job itself then reports
    why)."""
    from omegaconf import OmegaConf

    try:
        return OmegaConf.to_container(_compose(job, args), resolve=True)
    except Exception as exc:  # noqa: BLE001 - any composition error is the job's to report
        log.warning("nser.%s %s does not compose (%s); hashing its overrides", job, args, exc)
        return None


def own_keys(job: str, args: Sequence[str]) -> set[str] | None:
    """The top-level nodes of the job's own configuration: those it has under the neutral
    ``preset=default``, plus those of the jobs it forwards its overrides to (``FORWARDS_TO``).

    A preset is global (``@package _global_``): ``preset=quick`` gives every job the nodes of
    every other job (``benchmark``, ``eval``, ...), which the job never reads. Left in the hash,
    an edit to the preset's benchmark list would re-run every stage. None when the job does not
    compose. Only the overrides that choose a group or set a top-level value (``experiment=``,
    ``sim=``, ``seed=``) enter: a dotted one sets a node, it does not make one the job's."""
    neutral = []
    for a in args:
        key = a.split("=", 1)[0].lstrip("+~")
        if "=" in a and "." not in key:
            neutral.append("preset=default" if key == "preset" else a)
    try:
        keys = set(_compose(job, neutral).keys())
        for other in FORWARDS_TO.get(job, ()):
            keys |= set(_compose(other, ["preset=default"]).keys())
    except Exception:  # noqa: BLE001 - resolved_config reports it
        return None
    return {str(k) for k in keys}


def stage_hash(job: str, args: Sequence[str]) -> str:
    """A hash of what the stage will run: its job and the nodes of its composed configuration
    that the job reads (:func:`own_keys`; so an edited config file changes it too, an edit to
    another job's part of a preset does not), or its overrides when the configuration does not
    compose."""
    cfg = resolved_config(job, args)
    if cfg is None:
        doc: dict[str, Any] = {"job": job, "args": list(args)}
    else:
        keys = own_keys(job, args)
        doc = {"job": job, "config": cfg if keys is None else {k: cfg[k] for k in cfg if k in keys}}
    text = json.dumps(doc, sort_keys=True, default=str)
    return hashlib.sha256(text.encode()).hexdigest()[:10]


def completed(folder: Path) -> dict[str, Any] | None:
    """The stage's summary if it finished well, else None."""
    f = folder / "summary.json"
    if not f.is_file():
        return None
    try:
        s = read_json(f)
    except (OSError, ValueError):
        return None
    return s if isinstance(s, dict) and s.get("status") == "ok" else None


def run_job(
    job: str, args: Sequence[str], folder: Path, env: Mapping[str, str] | None = None
) -> float:
    """``python -m nser.<job> args hydra.run.dir=folder``; its output goes to this terminal."""
    cmd = [sys.executable, "-m", f"nser.{job}", *args, f"hydra.run.dir={folder}"]
    t0 = time.perf_counter()
    rc = subprocess.call(cmd, env={**os.environ, **(env or {})})
    if rc != 0:
        raise NserError(
            f"pipeline stage folder {folder} failed (exit status {rc}) running:\n  "
            + " ".join(cmd)
            + f"\nIts log is {folder}/{job}.log; fix the cause and run the pipeline again "
            "(finished stages are cached, this one resumes)."
        )
    return time.perf_counter() - t0
