"""``python -m nser.pipeline``: the whole method on the embedded twin, in one command.

generate perception data → train YOLO → train the splitter → capture the goal features →
teacher flights → label → train the student (sim) → teacher flights and labels in the shifted
twin → fine-tune → evaluate the teacher (oracle and learned) and the student (sim; shifted,
zero-shot and fine-tuned) → benchmark → report (``report.md``, ``report.html``).

Every stage is the job a user would run (:mod:`nser.stages`), cached under a hash of its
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

from nser import stages as st
from nser.core.errors import ConfigError, NserError
from nser.core.io import atomic_write_text, write_json
from nser.core.job import cli, git_commit, machine_info, to_container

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
    common = [f"preset={p.preset}", *[_forced(str(a)) for a in (to_container(p.common) or [])]]
    outputs: dict[str, dict] = {}
    records: list[dict] = []
    t_start = time.perf_counter()
    from rich.console import Console
    from rich.markup import escape

    console = Console(stderr=True)
    failed: dict[str, str] = {}  # stage → why (keep_going: the others still run)
    for i, name in enumerate(names, 1):
        stage = st.BY_NAME[name]
        missing = [n for n in stage.needs if n in failed]
        if missing:
            failed[name] = f"skipped: needs {', '.join(missing)}"
            console.rule(escape(f"[{i}/{len(names)}] {name}: skipped ({failed[name]})"))
            records.append(_record(name, stage, "", "", "skipped", 0.0, ""))
            write_json(out / "pipeline.json", {"stages": records})
            continue
        args = [*common, *stage.args(outputs), *[str(a) for a in overrides.get(name, [])]]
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
            console.rule(escape(f"[{i}/{len(names)}] {name}: cached ({folder.name})"))
        else:
            status = "resumed" if folder.exists() else "ran"
            console.rule(escape(f"[{i}/{len(names)}] {name}: {stage.what}"))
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
                records.append(_record(name, stage, h, str(folder), "failed", minutes, command))
                write_json(out / "pipeline.json", {"stages": records})
                continue
        outputs[name] = _enrich(name, done, folder)
        records.append(_record(name, stage, h, str(folder), status, minutes, command))
        write_json(out / "pipeline.json", {"stages": records})
    run_min = (time.perf_counter() - t_start) / 60
    result: dict[str, Any] = {
        "stages": {r["name"]: {k: r[k] for k in ("status", "minutes", "dir")} for r in records},
        "total_stage_minutes": round(sum(r["minutes"] for r in records), 2),
        "run_minutes": round(run_min, 2),
    }
    if p.report:
        result.update(write_report(cfg, out, outputs, records, run_min))
    if failed:
        raise NserError(
            "pipeline stages did not finish: "
            + "; ".join(f"{k} ({v})" for k, v in failed.items())
            + f". The others did{' and the report covers them' if p.report else ''}; see each "
            "stage's job.log, fix the cause and run the pipeline again (finished stages are cached)."
        )
    return result


def _record(
    name: str, stage: Any, h: str, folder: str, status: str, minutes: float, command: str
) -> dict[str, Any]:
    return {
        "name": name,
        "job": stage.job,
        "hash": h,
        "dir": folder,
        "status": status,
        "minutes": round(minutes, 2),
        "what": stage.what,
        "command": command,
    }


def write_report(cfg: DictConfig, out: Path, outputs: dict, records: list[dict], run_min: float):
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
    text, _ = build_markdown(outputs, records, meta, OmegaConf.to_yaml(cfg.pipeline), out)
    atomic_write_text(out / "report.md", text)
    atomic_write_text(out / "report.html", to_html(text, f"nser report — {meta['name']}", out))
    log.info("report: %s (and report.html)", out / "report.md")
    return {"report_md": str(out / "report.md"), "report_html": str(out / "report.html")}


def main() -> Any:
    return cli("pipeline", run)


if __name__ == "__main__":
    main()
