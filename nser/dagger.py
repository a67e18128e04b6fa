"""``python -m nser.dagger``: DAgger rounds of the student (Ross et al., AISTATS 2011).

A student distilled from teacher flights meets, in its own flights, states no teacher flight
passed through; where it regresses poorly there its errors compound. Each round here:

1. **flights** — ``nser.generate controller=teacher generate.teacher.dagger.student=<previous
   round's student>``: the student flies, the teacher by blocks (probability ``dagger.beta``),
   and every frame keeps the teacher's command (:mod:`nser.flight.dagger`); the starts are new
   draws (``generate.seed = dagger.seed + round − 1``);
2. **labels** — ``nser.label`` on those flights;
3. **train** — ``nser.train experiment=student_dagger`` from the previous round's student on the
   original teacher labels plus every round's DAgger labels (the aggregate of DAgger).

Each step is the job a user would run, in ``round<r>-<step>-<hash>`` under this job's folder,
cached and resumed like the pipeline's stages; any override given to this job that is not its
own (``preset=quick``, ``++camera.width=320``) goes to the three jobs. Each round trains the
architecture of ``dagger.student`` (read from its checkpoint), whatever the preset's
``model.arch``: the paper's student stays the paper's student, and a student told the heading
(``model.heading_input``) stays told it.
"""

from __future__ import annotations

import logging
from pathlib import Path
from typing import Any

from omegaconf import DictConfig

from nser.app import stages as st
from nser.app.job import cli, to_container
from nser.core.errors import ConfigError, DataError

log = logging.getLogger("nser")

OWN_KEYS = ("dagger.", "hydra.", "seed=")  # this job's overrides, not forwarded


def forwarded(task_overrides: list[str]) -> list[str]:
    """The overrides of this job that its three jobs get (``preset=``, ``camera.*``, ...)."""
    out = []
    for o in task_overrides:
        key = o.lstrip("+~")
        if not key.startswith(OWN_KEYS):
            out.append(o)
    return out


def _task_overrides() -> list[str]:
    from hydra.core.hydra_config import HydraConfig

    if not HydraConfig.initialized():
        return []
    return list(HydraConfig.get().overrides.task)


def _listed(value: Any, key: str) -> list[str]:
    items = [value] if isinstance(value, str) else list(value or [])
    if not items:
        raise ConfigError(f"{key} is empty: give the teacher labels the student was trained on.")
    for f in items:
        if not Path(str(f)).is_file():
            raise DataError(
                f"{key} lists {f}, which does not exist; give the labels.csv of `python -m "
                "nser.label` the round-0 student was trained on."
            )
    return [str(f) for f in items]


def student_model(ckpt: str) -> tuple[str, bool]:
    """The ``model.arch`` and ``model.heading_input`` a student checkpoint of this project
    holds (DataError otherwise)."""
    from nser.training.tasks import _read_checkpoint

    state = _read_checkpoint(ckpt, key="dagger.student")
    try:
        hp = state["hyper_parameters"]
        return str(hp["arch"]), bool(hp.get("heading_input", False))
    except (KeyError, TypeError, AttributeError) as exc:
        raise DataError(
            f"dagger.student={ckpt} is not a student checkpoint of this project (no {exc}); give "
            "the best_checkpoint of `python -m nser.train experiment=student_pretrain_sim`."
        ) from exc


def round_steps(
    d: dict, seed: int, r: int, student: str, arch: str = "student_fast", told: bool = False
) -> list[tuple[str, str, list[str]]]:
    """The (step, job, overrides) of round ``r``'s three steps, without what comes from the step
    before (the flights' folder, the labels so far): :func:`run` adds those as it goes."""
    return [
        (
            "flights",
            "generate",
            [
                "controller=teacher",
                f"generate.seed={int(d['seed']) + r - 1}",
                f"generate.teacher.runs_per_pose={int(d['runs_per_pose'])}",
                f"generate.teacher.val_runs_per_pose={int(d['val_runs_per_pose'])}",
                f"generate.teacher.gimbals=[{','.join(str(float(g)) for g in d['gimbals'])}]",
                f"generate.teacher.dagger.student={student}",
                f"generate.teacher.dagger.beta={float(d['beta'])}",
                f"generate.teacher.dagger.hold_steps={int(d['hold_steps'])}",
                "generate.teacher.disturbance.std=[0,0,0]",  # the student's errors disturb
                "generate.progress=false",
            ],
        ),
        ("labels", "label", ["label.progress=false"]),
        (
            "train",
            "train",
            [
                "experiment=student_dagger",
                f"seed={seed}",
                f"model.arch={arch}",
                *(["model.heading_input=true"] if told else []),  # earlier caches keep their keys
            ],
        ),
    ]


def _step(out: Path, r: int, name: str, job: str, args: list[str]) -> dict:
    """Run one step (or take it from its cache); its summary."""
    folder = out / f"round{r}-{name}-{st.stage_hash(job, args)}"
    done = st.completed(folder)
    if done is None:
        log.info("DAgger round %d: %s (%s)", r, name, folder.name)
        st.run_job(job, args, folder)
        done = st.completed(folder)
        if done is None:
            raise DataError(f"{folder} finished without an ok summary.json; see its log.")
    else:
        log.info("DAgger round %d: %s cached (%s)", r, name, folder.name)
    return {**done, "dir": str(folder)}


def run(cfg: DictConfig, out: Path) -> dict:
    c = to_container(cfg)
    d = c["dagger"]
    student = str(d["student"])
    if not Path(student).is_file():
        raise DataError(
            f"dagger.student={student} does not exist; give the best_checkpoint of `python -m "
            "nser.train experiment=student_pretrain_sim` (its summary.json)."
        )
    labels = _listed(d["labels"], "dagger.labels")
    rounds = int(d["rounds"])
    arch, told = student_model(student) if rounds > 0 else ("", False)
    common = forwarded(_task_overrides())
    goal = [f"goal.file={d['goal_file']}"] if d.get("goal_file") else []
    # the scenes the flights fly in and their labels rebuild (train has no sim)
    scene = [f"sim={d['sim']}"] if d.get("sim") else []
    history = []
    for r in range(1, rounds + 1):
        flights, lab, train = round_steps(d, int(c["seed"]), r, student, arch, told)
        f = _step(out, r, flights[0], flights[1], [*common, *scene, *flights[2]])
        lab_args = [*common, *scene, *lab[2], f"label.source={f['dir']}", *goal]
        lb = _step(out, r, lab[0], lab[1], lab_args)
        labels = [*labels, str(lb["labels_csv"])]
        train_args = [
            *common,
            *train[2],
            f"data.labels=[{','.join(labels)}]",
            f"init_checkpoint={student}",
        ]
        tr = _step(out, r, train[0], train[1], train_args)
        student = str(tr["best_checkpoint"])
        history.append(
            {
                "round": r,
                "flights_dir": f["dir"],
                "flights": f.get("runs"),
                "frames": f.get("frames_total"),
                "labelled": lb.get("labelled"),
                "labels_csv": lb["labels_csv"],
                "train_dir": tr["dir"],
                "best_checkpoint": student,
                "best_score": tr.get("best_score"),
            }
        )
        log.info("DAgger round %d: student %s", r, student)
    return {
        "rounds": history,
        "labels": labels,
        "best_checkpoint": student,
        "initial_student": str(d["student"]),
    }


def main() -> Any:
    return cli("dagger", run)


if __name__ == "__main__":
    main()
