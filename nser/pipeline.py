"""``python -m nser.pipeline``: the whole method on the embedded twin, in one command.

generate perception data → train YOLO → train the splitter → capture the goal features →
teacher flights → label → train the student (sim) → teacher flights and labels in the shifted
twin → fine-tune → evaluate the teacher (oracle and learned) and the student (sim; shifted,
zero-shot and fine-tuned) → benchmark → report (``report.md``, ``report.html``).

Every stage is the job a user would run (:mod:`nser.app.stages`), cached under a hash of its
configuration and resumed after an interruption; ``pipeline.stages=[...]`` runs a subset (and
what it needs). ``pipeline.json`` records each stage's folder, status and time.
"""

from __future__ import annotations

import datetime as dt
import logging
import shlex
import sys
import time
from pathlib import Path
from typing import Any

from omegaconf import DictConfig, OmegaConf

from nser.app import stages as st
from nser.app.job import cli, git_commit, machine_info, to_container
from nser.core.errors import ConfigError, NserError
from nser.core.io import atomic_write_text, read_json, write_json

log = logging.getLogger("nser")


def _selected(value: Any) -> list[str]:
    if value in (None, "all", ["all"]):
        return list(st.STAGE_NAMES)
    if isinstance(value, str):
        return [value]
    return [str(v) for v in value]


def _forced(arg: str) -> str:
    """``a.b=v`` → ``++a.b=v``: a common override must not fail on jobs without that key."""
    key = arg.split("=", 1)[0]
    return f"++{arg}" if "=" in arg and "." in key and not key.startswith(("+", "~")) else arg


def _stage_config(folder: Path) -> dict:
    """The resolved config a stage ran with (Hydra's copy in its folder)."""
    f = folder / ".hydra" / "config.yaml"
    return OmegaConf.to_container(OmegaConf.load(f), resolve=False) if f.is_file() else {}


def _enrich(name: str, summary: dict, folder: Path) -> dict:
    """Facts later stages need that a job's summary does not carry (from its saved config)."""
    out = {**summary, "dir": str(folder)}
    cfg = _stage_config(folder)
    if name == "train_yolo":
        out.setdefault("imgsz", cfg.get("yolo", {}).get("imgsz", 320))
    if name in ("train_student", "finetune"):
        out.setdefault("arch", cfg.get("model", {}).get("arch", "student"))
    return out


def run(cfg: DictConfig, out: Path) -> dict:
    p = cfg.pipeline
    overrides = to_container(p.overrides) or {}
    unknown = sorted(set(overrides) - set(st.STAGE_NAMES))
    if unknown:
        raise ConfigError(
            f"pipeline.overrides names unknown stages {unknown}; stages: {', '.join(st.STAGE_NAMES)}."
        )
    names = st.closure(
        _selected(OmegaConf.to_object(p.stages) if OmegaConf.is_config(p.stages) else p.stages)
    )
    for name, why in st.unavailable(names).items():
        log.warning("stage %s is left out: %s", name, why)
        names.remove(name)
    common = [f"preset={p.preset}", *[_forced(str(a)) for a in (to_container(p.common) or [])]]
    seeds_cfg = p.get("seeds")
    seeds = _seeds(to_container(seeds_cfg) if OmegaConf.is_config(seeds_cfg) else seeds_cfg)
    records: list[dict] = []
    by_seed: dict[int | None, dict[str, dict]] = {}
    failed_all: dict[str, str] = {}
    t_start = time.perf_counter()
    from rich.console import Console

    console = Console(stderr=True)
    for seed in seeds:
        outputs: dict[str, dict] = {}
        failed: dict[str, str] = {}  # stage → why (keep_going: the others still run)
        _run_stages(names, seed, common, overrides, out, p, console, outputs, records, failed)
        by_seed[seed] = outputs
        tag = "" if seed is None else f"@seed{seed}"
        failed_all.update({f"{k}{tag}": v for k, v in failed.items()})
    run_min = (time.perf_counter() - t_start) / 60
    result: dict[str, Any] = {
        "stages": {
            r["name"] + ("" if r.get("seed") is None else f"@seed{r['seed']}"): {
                k: r[k] for k in ("status", "minutes", "dir")
            }
            for r in records
        },
        "total_stage_minutes": round(sum(r["minutes"] for r in records), 2),
        "run_minutes": round(run_min, 2),
    }
    if p.report:
        if seeds == [None]:
            result.update(write_report(cfg, out, by_seed[None], records, run_min))
        else:
            for seed in seeds:
                rec = [r for r in records if r.get("seed") == seed]
                result.update(
                    write_report(cfg, out, by_seed[seed], rec, run_min, suffix=f"_seed{seed}")
                )
            result.update(write_seeds_report(out, by_seed))
    if failed_all:
        raise NserError(
            "pipeline stages did not finish: "
            + "; ".join(f"{k} ({v})" for k, v in failed_all.items())
            + f". The others did{' and the report covers them' if p.report else ''}; see each "
            "stage's log (<job>.log in its folder), fix the cause and run the pipeline again (finished stages are cached)."
        )
    return result


def _seeds(value: Any) -> list[int | None]:
    """``pipeline.seeds``: null (one run, the configs' own seeds) or distinct integers >= 0."""
    if value is None:
        return [None]
    seeds = value if isinstance(value, list) else [value]
    if not seeds or not all(
        isinstance(s, int) and not isinstance(s, bool) and s >= 0 for s in seeds
    ):
        raise ConfigError(
            f"pipeline.seeds={value!r}: give null or a list of integers >= 0, e.g. "
            "pipeline.seeds=[0,1,2]."
        )
    if len(set(seeds)) != len(seeds):
        raise ConfigError(f"pipeline.seeds={value!r} names a seed twice; list each seed once.")
    return list(seeds)


def _seed_args(stage: Any, seed: int | None) -> list[str]:
    """The overrides that make a training stage use ``seed`` (null: none). Seed 0 is every
    training config's default, so its stages are those of a run without pipeline.seeds."""
    if seed is None or stage.job not in ("train", "dagger"):
        return []
    args = [f"seed={seed}"]
    if stage.name == "train_yolo" and seed != 0:  # ultralytics' seed (yolo.seed, default 0)
        args.append(f"++yolo.seed={seed}")
    return args


def _run_stages(
    names: list[str],
    seed: int | None,
    common: list[str],
    overrides: dict,
    out: Path,
    p: Any,
    console: Any,
    outputs: dict[str, dict],
    records: list[dict],
    failed: dict[str, str],
) -> None:
    """The stages of one seed, in order; fills ``outputs``, ``records`` and ``failed``."""
    from rich.markup import escape

    tag = "" if seed is None else f"@seed{seed}"
    for i, name in enumerate(names, 1):
        stage = st.BY_NAME[name]
        missing = [n for n in stage.needs if n in failed]
        if missing:
            failed[name] = f"skipped: needs {', '.join(missing)}"
            console.rule(escape(f"[{i}/{len(names)}] {name}{tag}: skipped ({failed[name]})"))
            records.append(_record(name, stage, "", "", "skipped", 0.0, "", seed))
            write_json(out / "pipeline.json", {"stages": records})
            continue
        args = [
            *common,
            *stage.args(outputs),
            *[str(a) for a in overrides.get(name, [])],
            *_seed_args(stage, seed),
        ]
        h = st.stage_hash(stage.job, args)
        folder = out / f"{name}-{h}"
        command = shlex.join(
            [
                sys.executable.rsplit("/", 1)[-1],
                "-m",
                f"nser.{stage.job}",
                *args,
                f"hydra.run.dir={folder}",
            ]
        )
        done = st.completed(folder)
        if done is not None:
            status, minutes = "cached", float(done.get("elapsed_s", 0.0)) / 60
            console.rule(escape(f"[{i}/{len(names)}] {name}{tag}: cached ({folder.name})"))
        else:
            status = "resumed" if folder.exists() else "ran"
            console.rule(escape(f"[{i}/{len(names)}] {name}{tag}: {stage.what}"))
            console.print(command, style="dim", markup=False, highlight=False)
            t0 = time.perf_counter()
            try:
                minutes = st.run_job(stage.job, args, folder) / 60
                done = st.completed(folder)
                if done is None:
                    raise ConfigError(f"stage {name} ended without an ok summary.json in {folder}.")
            except NserError as exc:
                if not p.keep_going:
                    raise
                failed[name] = str(exc).splitlines()[0]
                minutes = (time.perf_counter() - t0) / 60
                log.error("stage %s failed; the stages that do not need it go on: %s", name, exc)
                records.append(
                    _record(name, stage, h, str(folder), "failed", minutes, command, seed)
                )
                write_json(out / "pipeline.json", {"stages": records})
                continue
        outputs[name] = _enrich(name, done, folder)
        records.append(_record(name, stage, h, str(folder), status, minutes, command, seed))
        write_json(out / "pipeline.json", {"stages": records})


def _record(
    name: str,
    stage: Any,
    h: str,
    folder: str,
    status: str,
    minutes: float,
    command: str,
    seed: int | None = None,
) -> dict[str, Any]:
    return {
        **({} if seed is None else {"seed": seed}),
        "name": name,
        "job": stage.job,
        "hash": h,
        "dir": folder,
        "status": status,
        "minutes": round(minutes, 2),
        "what": stage.what,
        "command": command,
    }


def write_report(
    cfg: DictConfig,
    out: Path,
    outputs: dict,
    records: list[dict],
    run_min: float,
    suffix: str = "",
):
    import torch

    from nser.report.document import build_markdown, to_html

    meta = {
        "name": str(cfg.pipeline.name),
        "preset": str(cfg.pipeline.preset),
        "machine": machine_info(),
        "device": f"CUDA {torch.cuda.get_device_name(0)}"
        if torch.cuda.is_available()
        else "no GPU",
        "git_commit": git_commit(),
        "finished": dt.datetime.now().strftime("%Y-%m-%d %H:%M"),
        "total_min": sum(r["minutes"] for r in records),
        "run_min": run_min,
    }
    planned = [(s.name, s.what) for s in st.STAGES]
    text, _ = build_markdown(
        outputs, records, meta, OmegaConf.to_yaml(cfg.pipeline), out, planned=planned
    )
    md, page = out / f"report{suffix}.md", out / f"report{suffix}.html"
    atomic_write_text(md, text)
    atomic_write_text(page, to_html(text, f"nser report — {meta['name']}{suffix}", out))
    log.info("report: %s (and %s)", md, page.name)
    return {f"report{suffix}_md": str(md), f"report{suffix}_html": str(page)}


def write_seeds_report(out: Path, by_seed: dict[int | None, dict[str, dict]]) -> dict[str, str]:
    """``seeds.md`` / ``seeds.json``: every evaluation stage per seed and mean ± sd over seeds."""
    from nser.report.document import EVAL_STAGES
    from nser.report.seeds import seeds_summary, seeds_table

    docs: dict[int, dict[str, dict]] = {}
    folders: dict[str, set[str]] = {}
    for seed, outputs in by_seed.items():
        docs[int(seed)] = {}
        for stage, label in EVAL_STAGES:
            o = outputs.get(stage)
            f = Path(o["dir"]) / "metrics.json" if o else None
            if f is not None and f.is_file():
                docs[int(seed)][label] = read_json(f)
                folders.setdefault(label, set()).add(str(o["dir"]))
    summary = seeds_summary(docs)
    shared = [label for label, dirs in folders.items() if len(dirs) == 1 and len(docs) > 1]
    text = [
        f"# Over training seeds {sorted(docs)}",
        "",
        "Each seed trains the learned parts (YOLO, splitter, student and its DAgger rounds, "
        "fine-tuning) anew and "
        "evaluates them; the data, the goal and the oracle teacher are the same for every seed. "
        "sd: sample standard deviation over seeds (the spread of training); each evaluation's "
        "own 95 % intervals over flights are in its report_seed<S>.md.",
        "",
        seeds_table(summary),
    ]
    if shared:
        text.append(f"The same folder for every seed (nothing learned): {', '.join(shared)}.\n")
    write_json(out / "seeds.json", summary)
    atomic_write_text(out / "seeds.md", "\n".join(text))
    log.info("over seeds: %s", out / "seeds.md")
    return {"seeds_md": str(out / "seeds.md"), "seeds_json": str(out / "seeds.json")}


def main() -> Any:
    return cli("pipeline", run)


if __name__ == "__main__":
    main()
