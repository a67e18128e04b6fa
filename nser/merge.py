"""``python -m nser.merge merge.parts=[DIR,...]`` (or ``merge.sweep=DIR``): one evaluation from
the parts of a fanned-out suite.

``nser.evaluate`` runs the 8-pose suite in parts (``-m eval.poses=[left],[right]``, or
``eval.run_offset``) as separate jobs, on any Hydra launcher. This job joins their per-flight
records (``flights/*.json|csv``) into one ``metrics.json``, ``table.md`` and the plots, exactly as
if the suite had run as one job (run seeds depend only on seed, pose and run index). Parts must
come from the same configuration (controller, perception, sim, camera, drone, flight, backend,
goal, seed) and must not share a flight.
"""

from __future__ import annotations

import logging
import shutil
from pathlib import Path
from typing import Any

from omegaconf import DictConfig

from nser.app.job import cli, to_container
from nser.core.errors import ConfigError, DataError
from nser.core.io import read_json, write_json

log = logging.getLogger(__name__)

# what makes flights of two parts comparable (the same experiment)
SAME_KEYS = ("controller", "perception", "sim", "camera", "drone", "flight", "backend", "goal")
SAME_EVAL_KEYS = ("seed",)


def _flatten(d: Any, prefix: str = "") -> dict[str, Any]:
    if isinstance(d, dict):
        out: dict[str, Any] = {}
        for k, v in d.items():
            out.update(_flatten(v, f"{prefix}{k}."))
        return out
    return {prefix[:-1]: d}


def part_dirs(parts: list[str] | None, sweep: str | None) -> list[Path]:
    """The evaluation folders named by ``merge.parts`` and/or found under ``merge.sweep``."""
    dirs = [Path(str(p)) for p in (parts or [])]
    if sweep:
        root = Path(str(sweep))
        if not root.is_dir():
            raise DataError(
                f"merge.sweep={sweep} is not a folder (a `nser.evaluate -m` sweep dir)."
            )
        found = sorted(
            (d for d in root.iterdir() if (d / "metrics.json").is_file()),
            key=lambda d: (not d.name.isdigit(), int(d.name) if d.name.isdigit() else 0, d.name),
        )
        if not found:
            raise DataError(f"merge.sweep={sweep} has no sub-folder with a metrics.json.")
        dirs += found
    if not dirs:
        raise ConfigError(
            "nothing to merge: give merge.parts=[DIR1,DIR2] (evaluation folders) or "
            "merge.sweep=DIR (the sweep folder of `python -m nser.evaluate -m ...`)."
        )
    seen: set[Path] = set()
    for d in dirs:
        if d.resolve() in seen:
            raise ConfigError(f"merge.parts names {d} twice; list each part once.")
        seen.add(d.resolve())
        if not (d / "metrics.json").is_file():
            raise DataError(
                f"{d} is not a finished evaluation (no metrics.json); run or resume it with "
                f"`python -m nser.evaluate ... hydra.run.dir={d}`."
            )
        if not (d / "flights").is_dir():
            raise DataError(f"{d} has no flights/ folder: it is not an nser.evaluate output.")
    return dirs


def part_config(d: Path) -> dict:
    from nser.training.tracking import read_run_config

    cfg = read_run_config(d)
    if not cfg:
        raise DataError(
            f"{d} has no saved config (resolved_config.yaml or .hydra/config.yaml); only "
            "folders written by `python -m nser.evaluate` can be merged."
        )
    return cfg


def check_same_config(configs: list[dict], dirs: list[Path]) -> None:
    """Refuse parts of different experiments, naming the keys that differ."""
    ref = configs[0]

    def comparable(c: dict) -> dict[str, Any]:
        flat = _flatten({k: c.get(k) for k in SAME_KEYS})
        flat.update({f"eval.{k}": (c.get("eval") or {}).get(k) for k in SAME_EVAL_KEYS})
        return flat

    a = comparable(ref)
    for c, d in zip(configs[1:], dirs[1:], strict=True):
        b = comparable(c)
        diff = sorted(k for k in set(a) | set(b) if a.get(k) != b.get(k))
        if diff:
            shown = "; ".join(f"{k}: {a.get(k)!r} vs {b.get(k)!r}" for k in diff[:6])
            more = f" (and {len(diff) - 6} more)" if len(diff) > 6 else ""
            raise ConfigError(
                f"cannot merge {dirs[0]} and {d}: they evaluate different configurations "
                f"({shown}{more}). Merge only the parts of one suite (same controller, perception, "
                "sim, camera, drone, flight, backend, goal and eval.seed)."
            )
    # the same config can name files of other content (a goal file, a checkpoint rewritten in
    # place): the parts' resume records hold them by content (nser.core.resume)
    from nser.core.resume import RESUME_FILE, describe_changes

    records = [(d, read_json(d / RESUME_FILE)) for d in dirs if (d / RESUME_FILE).is_file()]
    for d, rec in records[1:]:
        if rec.get("key") != records[0][1].get("key"):
            raise ConfigError(
                f"cannot merge {records[0][0]} and {d}: their flights were made with different "
                f"configurations or sources ({describe_changes(records[0][1].get('config', {}), rec.get('config', {}))})."
            )


def part_flights(d: Path, doc: dict) -> list[tuple[dict, Path]]:
    """(flight summary, its csv) of the flights that this part's metrics.json counts."""
    part = doc.get("part") or {}
    poses = list(doc.get("poses", {}))
    lo = int(part.get("run_offset", 0))
    hi = lo + int(part["runs_per_pose"]) if "runs_per_pose" in part else None
    out = []
    for f in sorted((d / "flights").glob("*.json")):
        s = read_json(f)
        if s.get("pose") not in poses:
            continue
        k = int(s.get("run", -1))
        if k < lo or (hi is not None and k >= hi):
            continue
        csv = f.with_suffix(".csv")
        if not csv.is_file():
            raise DataError(f"{csv} is missing (a flight record without its log); re-run {d}.")
        out.append((s, csv))
    if len(out) != int(doc.get("runs", len(out))):
        raise DataError(
            f"{d}/metrics.json counts {doc.get('runs')} runs but flights/ holds {len(out)} of them; "
            f"resume that evaluation (`python -m nser.evaluate ... hydra.run.dir={d}`) first."
        )
    return out


def run(cfg: DictConfig, out: Path) -> dict:
    from nser.app.evaluation import write_latency
    from nser.report.evaluation import report
    from nser.report.metrics import metrics_document
    from nser.report.tables import percent

    m = to_container(cfg)["merge"]
    dirs = part_dirs(m.get("parts"), m.get("sweep"))
    if any(d.resolve() == out.resolve() for d in dirs):
        raise ConfigError(f"the merge output {out} is one of its parts; choose hydra.run.dir=DIR.")
    docs = [read_json(d / "metrics.json") for d in dirs]
    configs = [part_config(d) for d in dirs]
    check_same_config(configs, dirs)
    flights: dict[tuple[str, int], tuple[dict, Path, Path]] = {}
    for d, doc in zip(dirs, docs, strict=True):
        for s, csv in part_flights(d, doc):
            key = (s["pose"], int(s["run"]))
            if key in flights:
                raise ConfigError(
                    f"run {key[1]} of pose {key[0]} is in both {flights[key][2]} and {d}: parts "
                    "must not overlap (split poses with eval.poses, or runs with eval.run_offset)."
                )
            flights[key] = (s, csv, d)
    c = configs[0]
    order = list((c.get("sim") or {}).get("poses") or [])
    present = {p for p, _ in flights}
    poses = [p for p in order if p in present] + sorted(present - set(order))
    fdir = out / "flights"
    fdir.mkdir(parents=True, exist_ok=True)
    records = []
    for key in sorted(flights, key=lambda k: (poses.index(k[0]), k[1])):
        s, csv, _ = flights[key]
        for src in (csv, csv.with_suffix(".json"), csv.with_suffix(".mp4")):
            if src.is_file():
                shutil.copyfile(src, fdir / src.name)
        records.append(s)
    counts = {p: sum(1 for q, _ in flights if q == p) for p in poses}
    first = docs[0]
    extra = {
        k: first[k]
        for k in ("ibvs_mode", "label", "car_size_m", "goal_points", "checkpoint_run")
        if k in first
    }
    doc = metrics_document(
        records,
        first["controller"],
        first["perception"],
        poses,
        runs_per_pose=counts[poses[0]] if len(set(counts.values())) == 1 else None,
        **extra,
        merged_from=[str(d) for d in dirs],
    )
    total = sum(int(d["runs"]) for d in docs)
    if doc["runs"] != total:  # guarded above; keeps the invariant explicit
        raise DataError(f"merged {doc['runs']} flights but the parts count {total}.")
    write_json(out / "metrics.json", doc)
    if (dirs[0] / "goal.json").is_file():
        shutil.copyfile(dirs[0] / "goal.json", out / "goal.json")
    report(out, doc, c)
    write_latency(out / "latency.json", fdir, sorted(flights))  # the controller's, wall clock
    mean = doc["mean"]
    log.info(
        "merged %d parts, %d flights: success %s",
        len(dirs),
        doc["runs"],
        percent(mean["success_rate"]),
    )
    return {
        "metrics_json": str(out / "metrics.json"),
        "parts": [str(d) for d in dirs],
        "runs": doc["runs"],
        "mean": mean,
        "objective": mean["error_px"],
    }


def main() -> Any:
    return cli("merge", run)


if __name__ == "__main__":
    main()
