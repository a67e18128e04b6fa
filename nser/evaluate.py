"""``python -m nser.evaluate``: the 8-pose suite — N seeded runs a pose in worker processes.

Writes ``flights/<pose>_<k>.csv|json`` (one per flight, atomically; a re-run into the same
``hydra.run.dir`` resumes and skips finished flights), ``metrics.json`` (docs/results_method.md), a markdown
table in the layout of paper Table 3, and the trajectory and evolution plots.

Fan-out: ``eval.poses`` and ``eval.run_offset`` select a part of the suite, so parts run as
separate jobs (``-m eval.poses=[left],[right]``, on any Hydra launcher); run seeds depend only on
(seed, pose, run index), so the parts are the flights of the whole suite, and
``python -m nser.merge`` joins them into one ``metrics.json``.

``ckpt=PATH`` alone evaluates a student checkpoint: it selects ``controller=student`` and takes
the sim and camera the model was trained for from the saved config of the run that made it
(its training run, followed back through its label tables to the teacher flights);
command-line values still win.
"""

from __future__ import annotations

import json
import logging
from pathlib import Path
from typing import Any

import pandas as pd
from omegaconf import DictConfig

from nser.app.evaluation import flight_name, write_latency
from nser.app.job import cli, parallel, to_container
from nser.app.schema import validate_config
from nser.core.errors import ConfigError, DataError
from nser.core.io import atomic_write_text, read_json, write_json
from nser.core.resume import check_folder, config_key, identify_files, without_unkeyed
from nser.flight.goal import save_goal
from nser.flight.loop import FlightOptions, fly
from nser.flight.session import Session, build_session
from nser.report.evaluation import report
from nser.report.metrics import error_source, log_metrics, metrics_document
from nser.report.tables import percent
from nser.sim.poses import run_seed

log = logging.getLogger(__name__)

_SESSION: tuple[str, Session] | None = None  # (the config's key, its session) in this process


def _session(cfg: dict) -> Session:
    global _SESSION
    key = config_key(cfg)
    if _SESSION is None or _SESSION[0] != key:
        if _SESSION is not None:
            _SESSION[1].backend.close()
        _SESSION = (key, build_session(cfg))
    return _SESSION[1]


def fly_one(cfg: dict, pose: str, k: int, flights_dir: str) -> dict:
    """One evaluation flight (in a worker); writes its log and summary, returns the summary."""
    s = _session(cfg)
    seed = run_seed(int(cfg["eval"]["seed"]), pose, k)
    name = flight_name(pose, k)
    video = Path(flights_dir) / f"{name}.mp4" if cfg["eval"]["video"] else None
    opts = FlightOptions(monitor=s.monitor, monitor_goal=s.monitor_goal, video=video)
    anchored = getattr(s.controller, "heading", None) is not None  # keypoint_order=heading
    before = (s.controller.reordered, s.controller.unanchored) if anchored else (0, 0)
    res = fly(s.backend, s.controller, s.goal, cfg["flight"], pose, seed, opts)
    df = pd.DataFrame(res.rows)
    csv = Path(flights_dir) / f"{name}.csv"
    atomic_write_text(csv, df.to_csv(index=False, float_format="%.6g"))
    summary = {
        "pose": pose,
        "run": k,
        "seed": seed,
        "frames": len(df),
        "start": res.start,
        "error": res.error,
        "error_source": error_source(cfg["controller"]["name"], s.monitor),
        "dynamics": res.dynamics,  # the run's drone response and command latency (drawn per run)
        # frames whose keypoint order the car's heading changed, and frames without a yaw
        **(
            {
                "reordered_frames": s.controller.reordered - before[0],
                "unanchored_frames": s.controller.unanchored - before[1],
            }
            if anchored
            else {}
        ),
        **served_counts(df),
        **log_metrics(csv, res.status, cfg["flight"]["termination"], s.backend.intr.width),
    }
    write_json(Path(flights_dir) / f"{name}.json", summary)  # last: marks the flight done
    return summary


def served_counts(df: pd.DataFrame) -> dict:
    """``{"served_frames": {path: frames}}`` of a flight log whose perception has a tracking
    window (how each frame's car mask was found); empty for one without."""
    paths = df["served"].fillna("").astype(str) if "served" in df else pd.Series([], dtype=str)
    paths = paths[paths != ""]
    counts = {str(k): int(v) for k, v in paths.value_counts().items()}
    return {"served_frames": counts} if counts else {}


DOMAIN_GROUPS = ("sim", "camera")  # what a student checkpoint brings from its training data


def _task_overrides() -> list[str]:
    from nser.training.tracking import hydra_context

    return [o.lstrip("+~") for o in hydra_context().get("task_overrides", [])]


def _find_run_dir(path: Path, levels: int = 3) -> Path | None:
    """The run folder holding ``path`` (a checkpoint in ``<run>/checkpoints/``, a label table)."""
    from nser.training.tracking import RESOLVED_CONFIG

    d = path if path.is_dir() else path.parent
    for _ in range(levels + 1):
        if (d / RESOLVED_CONFIG).is_file() or (d / ".hydra" / "config.yaml").is_file():
            return d
        if d.parent == d:
            break
        d = d.parent
    return None


def domain_of_run(run_dir: Path, depth: int = 3) -> tuple[dict, str] | None:
    """(``{sim, camera}``, the run folder they come from): the run's own config when it has
    them, else the runs that produced its data (label tables → teacher flights)."""
    from nser.training.tracking import read_run_config

    rc = read_run_config(run_dir) or {}
    if all(isinstance(rc.get(g), dict) for g in DOMAIN_GROUPS):
        return {g: rc[g] for g in DOMAIN_GROUPS}, str(run_dir)
    if depth <= 0:
        return None
    sources = [*((rc.get("data") or {}).get("labels") or [])]
    src = (rc.get("label") or {}).get("source")
    sources += [src] if isinstance(src, str) else list(src or [])
    for s in sources:
        d = _find_run_dir(Path(str(s)))
        if d is not None and d.resolve() != Path(run_dir).resolve():
            found = domain_of_run(d, depth - 1)
            if found:
                return found
    return None


def _set_path(d: dict, dotted: list[str], value) -> None:
    for k in dotted[:-1]:
        d = d.setdefault(k, {})
    d[dotted[-1]] = value


def _get_path(d: dict, dotted: list[str]):
    for k in dotted:
        d = d[k]
    return d


def from_checkpoint(c: dict, overrides: list[str]) -> dict:
    """``ckpt=PATH``: the student controller and the sim/camera of the checkpoint's own run
    (values given on the command line win); records where they came from in ``c["checkpoint_run"]``."""
    ckpt = c.get("ckpt")
    if not ckpt:
        return c
    p = Path(str(ckpt))
    if p.is_dir():
        raise DataError(
            f"ckpt={ckpt} is a folder, not a checkpoint file; give the best_checkpoint named in "
            "the summary.json of a `python -m nser.train experiment=student_pretrain_sim` run."
        )
    if not p.is_file():
        raise DataError(
            f"ckpt={ckpt} does not exist; give the best_checkpoint of a `python -m nser.train "
            "experiment=student_pretrain_sim` run (see its summary.json)."
        )
    if c["controller"]["name"] != "student":
        if any(o.startswith("controller=") for o in overrides):
            raise ConfigError(
                f"ckpt={ckpt} is a student checkpoint but controller={c['controller']['name']} was "
                "chosen; drop the controller= override (ckpt selects controller=student), or drop ckpt."
            )
        import yaml

        from nser.app.job import CONF_DIR

        student = yaml.safe_load((Path(CONF_DIR) / "controller" / "student.yaml").read_text())
        c["controller"] = {**student, "checkpoint": str(ckpt)}
    info: dict = {"checkpoint": str(ckpt), "run_dir": None, "adopted": {}}
    run_dir = _find_run_dir(p)
    if run_dir is None or not c["eval"].get("from_checkpoint_run", True):
        if run_dir is None:
            log.warning("no saved run config beside %s: sim/camera as configured", ckpt)
        c["checkpoint_run"] = info
        return c
    info["run_dir"] = str(run_dir)
    found = domain_of_run(run_dir)
    if found is None:
        log.warning("the run %s does not say which sim/camera it was trained for", run_dir)
        c["checkpoint_run"] = info
        return c
    domain, source = found
    for g in DOMAIN_GROUPS:
        if any(o.startswith(f"{g}=") for o in overrides):
            continue  # the group was chosen on the command line
        new = json.loads(json.dumps(domain[g]))
        for o in overrides:  # single values given on the command line still win
            key = o.split("=", 1)[0]
            if key.startswith(f"{g}."):
                dotted = key.split(".")[1:]
                _set_path(new, dotted, _get_path(c[g], dotted))
        if new != c[g]:
            log.info("%s from the checkpoint's run (%s)", g, source)
        c[g] = new
        info["adopted"][g] = source
    c["checkpoint_run"] = info
    return c


# what selects flights of the suite, not what they are: parts of a suite share one folder's key
SELECTION_KEYS = ("poses", "runs_per_pose", "run_offset", "workers", "progress")


def eval_material(c: dict) -> dict:
    """What an evaluation folder's flights depend on: the whole job config (files by content)
    except the keys that select flights and the record of where a checkpoint's domain came from."""
    m = without_unkeyed({k: v for k, v in c.items() if k not in ("checkpoint_run", "hydra")})
    m["eval"] = {k: v for k, v in c["eval"].items() if k not in SELECTION_KEYS}
    return identify_files(m)


def run(cfg: DictConfig, out: Path) -> dict:
    c = from_checkpoint(to_container(cfg), _task_overrides())
    from nser.training.tracking import write_resolved_config

    validate_config(c)  # again (poses known, counts, ...): the sim/camera a checkpoint brought
    e = c["eval"]
    poses = list(e["poses"])
    offset = int(e.get("run_offset", 0) or 0)
    flights_dir = out / "flights"
    check_folder(
        out,
        "evaluate",
        eval_material(c),
        has_results=any(flights_dir.glob("*.json")),
        hint="Write to another folder (hydra.run.dir=DIR; by default each evaluation gets a new "
        "one) or delete this one.",
    )
    write_resolved_config(out, c, "evaluate")
    flights_dir.mkdir(parents=True, exist_ok=True)
    # goal features once, in the parent, stored beside the results
    s = build_session(c)
    save_goal(out / "goal.json", s.goal, s.backend.intr, s.goal_heading, source=s.goal_source)
    twin = getattr(s.backend, "twin", None)
    car_size = [2 * twin.scene.car.half_length, 2 * twin.scene.car.half_width] if twin else None
    width = s.backend.intr.width
    s.backend.close()
    jobs = [(p, k) for p in poses for k in range(offset, offset + int(e["runs_per_pose"]))]
    done = {}
    for p, k in jobs:
        f = flights_dir / f"{flight_name(p, k)}.json"
        csv = flights_dir / f"{flight_name(p, k)}.csv"
        if f.is_file() and csv.is_file():
            old = read_json(f)  # a finished flight: its metrics again, by today's definitions
            done[(p, k)] = {
                **old,
                **log_metrics(csv, old["status"], c["flight"]["termination"], width),
            }
    todo = [j for j in jobs if j not in done]
    from rich.progress import BarColumn, MofNCompleteColumn, Progress, TimeElapsedColumn

    with Progress(
        "[progress.description]{task.description}",
        BarColumn(),
        MofNCompleteColumn(),
        TimeElapsedColumn(),
        disable=not e["progress"],
    ) as bar:
        task = bar.add_task(
            f"evaluate {c['controller']['name']}/{c['perception']['name']}: {len(todo)} flights ({len(done)} done)",
            total=len(todo),
        )
        workers = min(int(e["workers"]), max(1, len(todo)))
        if workers <= 1:
            for p, k in todo:
                done[(p, k)] = fly_one(c, p, k, str(flights_dir))
                bar.advance(task)
        elif todo:

            def collect(t: tuple, summary: dict) -> None:
                done[(t[1], t[2])] = summary
                bar.advance(task)

            parallel(fly_one, [(c, p, k, str(flights_dir)) for p, k in todo], workers, collect)
    flights = [done[j] for j in jobs]
    doc = metrics_document(
        flights,
        c["controller"]["name"],
        c["perception"]["name"] if c["controller"]["name"] == "teacher" else "no perception",
        poses,
        ibvs_mode=c["controller"].get("ibvs", {}).get("mode"),
        label=c["controller"].get("label", c["controller"]["name"]),
        runs_per_pose=int(e["runs_per_pose"]),
        car_size_m=car_size,
        goal_points=s.goal.tolist(),
        part={"poses": poses, "run_offset": offset, "runs_per_pose": int(e["runs_per_pose"])},
        **({"checkpoint_run": c["checkpoint_run"]} if "checkpoint_run" in c else {}),
    )
    write_json(out / "metrics.json", doc)
    report(out, doc, c)
    lat = write_latency(out / "latency.json", flights_dir, jobs)
    m = doc["mean"]
    log.info(
        "success %s (converged %s, ended on a rule %s), error %.1f px, IoU %.3f",
        *(percent(m[f"{k}_rate"]) for k in ("success", "converged", "terminated_by_rule")),
        *(float("nan") if m[k] is None else m[k] for k in ("error_px", "iou")),  # 0.0 is a value
    )
    log.info(
        "controller latency in the loop: median %.1f ms, p95 %.1f ms; command delay %.0f ms mean",
        lat["ctrl_ms_median"],
        lat["ctrl_ms_p95"],
        lat["delay_ms_mean"],
    )
    return {
        "metrics_json": str(out / "metrics.json"),
        "mean": m,
        "objective": m["error_px"],
        "latency": lat,
    }


def main() -> Any:
    return cli("evaluate", run)


if __name__ == "__main__":
    main()
