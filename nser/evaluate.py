"""``python -m nser.evaluate``: the 8-pose suite — N seeded runs a pose in worker processes.

Writes ``flights/<pose>_<k>.csv|json`` (one per flight, atomically; a re-run into the same
``hydra.run.dir`` resumes and skips finished flights), ``metrics.json`` (DESIGN §6), a markdown
table in the layout of paper Table 3, and the trajectory and evolution plots.
"""

from __future__ import annotations

import logging
from pathlib import Path
from typing import Any

import pandas as pd
from omegaconf import DictConfig

from nser.core.errors import ConfigError
from nser.core.io import atomic_write_text, read_json, write_json
from nser.core.job import cli, parallel, to_container
from nser.flight.goal import save_goal
from nser.flight.loop import fly
from nser.flight.session import Session, build_session
from nser.report.metrics import flight_metrics, metrics_document
from nser.report.plots import evolution_plot, trajectories_plot
from nser.report.tables import status_table, table3
from nser.sim.poses import run_seed

log = logging.getLogger(__name__)

_SESSION: Session | None = None


def _session(cfg: dict) -> Session:
    global _SESSION
    if _SESSION is None:
        _SESSION = build_session(cfg)
    return _SESSION


def flight_name(pose: str, k: int) -> str:
    return f"{pose}_{k:03d}"


def fly_one(cfg: dict, pose: str, k: int, flights_dir: str) -> dict:
    """One evaluation flight (in a worker); writes its log and summary, returns the summary."""
    s = _session(cfg)
    seed = run_seed(int(cfg["eval"]["seed"]), pose, k)
    name = flight_name(pose, k)
    video = Path(flights_dir) / f"{name}.mp4" if cfg["eval"]["video"] else None
    res = fly(
        s.backend, s.controller, s.goal, cfg["flight"], pose, seed, monitor=s.monitor, video=video
    )
    df = pd.DataFrame(res.rows)
    atomic_write_text(
        Path(flights_dir) / f"{name}.csv", df.to_csv(index=False, float_format="%.6g")
    )
    summary = {
        "pose": pose,
        "run": k,
        "seed": seed,
        "frames": len(df),
        "start": res.start,
        "error": res.error,
        **flight_metrics(df, res.status),
    }
    write_json(Path(flights_dir) / f"{name}.json", summary)  # last: marks the flight done
    return summary


def run(cfg: DictConfig, out: Path) -> dict:
    c = to_container(cfg)
    e = c["eval"]
    poses = list(e["poses"])
    unknown = [p for p in poses if p not in c["sim"]["poses"]]
    if unknown:
        raise ConfigError(
            f"eval.poses has unknown poses {unknown}; known poses: {', '.join(c['sim']['poses'])}."
        )
    if int(e["runs_per_pose"]) < 1:
        raise ConfigError(f"eval.runs_per_pose={e['runs_per_pose']!r} must be >= 1.")
    flights_dir = out / "flights"
    flights_dir.mkdir(parents=True, exist_ok=True)
    # goal features once, in the parent, stored beside the results
    s = build_session(c)
    save_goal(out / "goal.json", s.goal, s.backend.intr, source=s.goal_source)
    twin = getattr(s.backend, "twin", None)
    car_size = [2 * twin.scene.car.half_length, 2 * twin.scene.car.half_width] if twin else None
    s.backend.close()
    jobs = [(p, k) for p in poses for k in range(int(e["runs_per_pose"]))]
    done = {}
    for p, k in jobs:
        f = flights_dir / f"{flight_name(p, k)}.json"
        if f.is_file() and (flights_dir / f"{flight_name(p, k)}.csv").is_file():
            done[(p, k)] = read_json(f)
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
    )
    write_json(out / "metrics.json", doc)
    report(out, doc, c)
    m = doc["mean"]
    log.info(
        "success %.0f %%, error %.1f px, IoU %.3f",
        100 * m["success_rate"],
        m["error_px"] or float("nan"),
        m["iou"] or float("nan"),
    )
    return {"metrics_json": str(out / "metrics.json"), "mean": m, "objective": m["error_px"]}


def report(out: Path, doc: dict, c: dict) -> None:
    """Table and plots of one evaluation folder."""
    label = f"{doc.get('label', doc['controller'])} ({doc['perception']})"
    atomic_write_text(
        out / "table.md",
        f"# Evaluation: {label}\n\n"
        + table3([doc], [label])
        + "\nStatus counts:\n\n"
        + status_table([doc], [label]),
    )
    logs: dict[str, list[pd.DataFrame]] = {p: [] for p in doc["poses"]}
    for f in sorted((out / "flights").glob("*.csv")):
        pose = f.stem.rsplit("_", 1)[0]
        if pose in logs:
            df = pd.read_csv(f)
            if not df.empty:
                logs[pose].append(df)
    room, goal = c["sim"]["room"], c["sim"]["goal"]
    car = tuple(doc.get("car_size_m") or (0.23, 0.16))
    trajectories_plot(
        logs,
        out / "trajectories.png",
        tuple(room["carpet_size"]),
        car,
        (goal["x"], goal["y"], goal["yaw_deg"]),
        title=f"Top-view trajectories — {label}",
    )
    evolution_plot(logs, out / "evolution.png", title=f"Commands and error over time — {label}")


def main() -> Any:
    return cli("evaluate", run)


if __name__ == "__main__":
    main()
