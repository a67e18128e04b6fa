import json
import sys
from pathlib import Path

import pandas as pd

from nser.flight.latency import suite_latency

tag = sys.argv[1]
rows = []
for name, label in [
    ("none", "none"),
    ("fixed150", "fixed 150 ms"),
    ("lat0_200", "fixed, 0–200 ms per run"),
    (
        "random",
        "flight=random (latency 0–200 ms + lag, gain, gusts; smoke: gusts 0–0.15 m/s, full: 0–0.05 m/s)",
    ),
    ("random_nowind", "flight=random without gusts (drone.randomize.wind_std=null)"),
    ("random_w05", "flight=random, gusts 0–0.05 m/s"),
    ("fixed500", "fixed 500 ms"),
    ("fixed1000", "fixed 1000 ms"),
]:
    d = Path(f"outputs/dynamics/{tag}_{name}")
    if not (d / "metrics.json").is_file():
        continue
    m = json.load(open(d / "metrics.json"))["mean"]
    logs = {}
    for f in sorted((d / "flights").glob("*.csv")):
        logs.setdefault(f.stem.rsplit("_", 1)[0], []).append(pd.read_csv(f))
    lat = suite_latency(logs)["all"]
    ci = m.get("success_ci95") or [float("nan")] * 2
    rows.append(
        f"| {label} | {m['success_count']}/{m['success_judged']} ({100 * m['success_rate']:.0f} %, CI {100 * ci[0]:.0f}–{100 * ci[1]:.0f} %) | {m['final_error_px']:.1f} | {m['error_px']:.1f} | {m['time_s']:.1f} | {lat['delay_ms_mean']:.0f} | {lat['ctrl_ms_median']:.1f} / {lat['ctrl_ms_p95']:.1f} | {', '.join(f'{k} {v}' for k, v in m['status_counts'].items())} |"
    )
print(
    "| command latency | success | final error (px) | error, last 3 s (px) | time (s) | mean delay (ms) | controller ms median / p95 | statuses |"
)
print("| --- | --- | --- | --- | --- | --- | --- | --- |")
print("\n".join(rows))
