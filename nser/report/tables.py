"""Markdown tables in the layout of the paper's Table 3 (per start pose: flight distance / time,
final error norm, IoU) with success rates added."""

from __future__ import annotations

from collections.abc import Mapping, Sequence


def _f(x, nd: int = 3) -> str:
    return "–" if x is None else f"{x:.{nd}f}"


def table3(docs: Sequence[Mapping], labels: Sequence[str] | None = None) -> str:
    """One row per (pose, controller); ``docs`` are ``metrics.json`` documents."""
    labels = list(
        labels or [f"{d.get('label', d['controller'])} ({d['perception']})" for d in docs]
    )
    poses = list(docs[0]["poses"].keys())
    lines = [
        "| Pose | Method | Flight (distance m / time s) ↓ | Norm error (px) ↓ | IoU ↑ | IoU box ↑ | Success | Runs |",
        "| --- | --- | --- | --- | --- | --- | --- | --- |",
    ]
    for pose in [*poses, "mean"]:
        for label, d in zip(labels, docs, strict=True):
            m = d["mean"] if pose == "mean" else d["poses"][pose]
            name = "**Mean**" if pose == "mean" else pose.replace("_", "-").title()
            lines.append(
                f"| {name} | {label} | {_f(m['distance_m'])} / {_f(m['time_s'])} | {_f(m['error_px'])} "
                f"| {_f(m['iou'])} | {_f(m['iou_bbox'])} | {100 * m['success_rate']:.0f} % | {m['runs']} |"
            )
    return "\n".join(lines) + "\n"


def status_table(docs: Sequence[Mapping], labels: Sequence[str] | None = None) -> str:
    labels = list(
        labels or [f"{d.get('label', d['controller'])} ({d['perception']})" for d in docs]
    )
    statuses = sorted({s for d in docs for s in d["mean"]["status_counts"]})
    lines = ["| Method | " + " | ".join(statuses) + " |", "| --- |" + " --- |" * len(statuses)]
    for label, d in zip(labels, docs, strict=True):
        c = d["mean"]["status_counts"]
        lines.append(f"| {label} | " + " | ".join(str(c.get(s, 0)) for s in statuses) + " |")
    return "\n".join(lines) + "\n"


def table4(doc: Mapping) -> str:
    """Per-frame latency per evaluator (paper Table 4 layout) from a ``benchmark.json``."""
    lines = [
        "| Evaluator | Device | Params | GFLOPs | Avg (ms) | Std | Median | Min | Max | FPS | Peak RSS (MB) |",
        "| --- | --- | --- | --- | --- | --- | --- | --- | --- | --- | --- |",
    ]
    for name, r in doc["evaluators"].items():
        lines.append(
            f"| {name.split('@')[0]} | {r.get('device', '')} | {r['params']:,} | {r['gflops']:.2f} "
            f"| {r['avg_ms']:.1f} | {r['std_ms']:.1f} | {r['median_ms']:.1f} | {r['min_ms']:.1f} "
            f"| {r['max_ms']:.1f} | {r['fps']:.1f} | {r.get('peak_rss_mb', '–')} |"
        )
    for device, sp in (doc.get("speedups") or {}).items():
        by_ref: dict[str, list[str]] = {}
        for k, v in sp.items():
            name, ref = k.split("_vs_", 1)
            by_ref.setdefault(ref, []).append(f"{name} {v:.1f}×")
        for ref, parts in by_ref.items():
            what = "the paper's teacher path" + (" in bf16" if ref.endswith("_bf16") else "")
            lines.append(f"\nSpeed-up over {what} ({ref}) on {device}: {', '.join(parts)}.")
    return "\n".join(lines) + "\n"
