"""The table (paper Table 3 layout, beside the paper's rows) and plots of one evaluation folder."""

from __future__ import annotations

from pathlib import Path

import pandas as pd

from nser.core.io import atomic_write_text
from nser.report.plots import evolution_plot, trajectories_plot
from nser.report.tables import status_table, table3, table3_vs_paper


def report(out: Path, doc: dict, c: dict) -> None:
    """Table and plots of one evaluation folder."""
    label = f"{doc.get('label', doc['controller'])} ({doc['perception']})"
    role = {"teacher": "teacher", "student": "student"}.get(doc["controller"])
    paper = (
        "\n## Beside the paper's Table 3 (simulation)\n\n" + table3_vs_paper([(label, role, doc)])
        if role and doc.get("ibvs_mode") != "classical"
        else ""
    )
    atomic_write_text(
        out / "table.md",
        f"# Evaluation: {label}\n\n"
        + table3([doc], [label])
        + "\nStatus counts:\n\n"
        + status_table([doc], [label])
        + paper,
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
