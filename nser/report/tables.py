"""Markdown tables in the layout of the paper's Table 3 (per start pose: flight distance / time,
final error norm, IoU) with arrival, convergence and termination rates and 95 % intervals
added; the paper's own Table 3 rows beside ours; Table 4 (latencies); the headline (the means
and the student's speed-up beside the paper's)."""

from __future__ import annotations

from collections.abc import Mapping, Sequence

from nser.report.paper import (
    PAPER_STUDENT_SPEEDUP,
    PAPER_TABLE3_NOTE,
    PAPER_TABLE3_SIM,
    PAPER_TABLE4,
    PAPER_TEACHER,
)


def _f(x, nd: int = 3) -> str:
    return "–" if x is None else f"{x:.{nd}f}"


def percent(rate: float | None) -> str:
    return "–" if rate is None else f"{100 * rate:.0f} %"


def value_ci(m: Mapping, key: str, nd: int = 3) -> str:
    """``mean [lo, hi]`` of a metric (its 95 % bootstrap interval when there is one)."""
    ci = m.get(f"{key}_ci95")
    text = _f(m.get(key), nd)
    return text if not ci else f"{text} [{ci[0]:.{nd}f}, {ci[1]:.{nd}f}]"


def rate_ci(m: Mapping, key: str) -> str:
    """``rate (k/n) [lo, hi] %`` with its Wilson interval; summaries without it show the rate."""
    rate = m.get(f"{key}_rate")
    n = m.get(f"{key}_judged")
    if rate is None or n is None:
        return percent(rate)
    ci = m.get(f"{key}_ci95")
    text = f"{percent(rate)} ({m[f'{key}_count']}/{n})"
    return text if not ci else f"{text} [{100 * ci[0]:.0f}, {100 * ci[1]:.0f}]"


def _labels(docs: Sequence[Mapping], labels: Sequence[str] | None) -> list[str]:
    return list(labels or [f"{d.get('label', d['controller'])} ({d['perception']})" for d in docs])


def _pose_name(pose: str) -> str:
    return "**Mean**" if pose == "mean" else pose.replace("_", "-").title()


def table3(docs: Sequence[Mapping], labels: Sequence[str] | None = None) -> str:
    """One row per (pose, controller); ``docs`` are ``metrics.json`` documents. Brackets: 95 %
    intervals (bootstrap of the mean; Wilson for rates)."""
    labels = _labels(docs, labels)
    poses = list(docs[0]["poses"].keys())
    lines = [
        "| Pose | Method | Flight (distance m / time s) ↓ | Norm error (px) ↓ | IoU ↑ | IoU box ↑ "
        "| Success (arrived) | Converged | Ended on a rule | Runs |",
        "| --- | --- | --- | --- | --- | --- | --- | --- | --- | --- |",
    ]
    for pose in [*poses, "mean"]:
        for label, d in zip(labels, docs, strict=True):
            m = d["mean"] if pose == "mean" else d["poses"][pose]
            lines.append(
                f"| {_pose_name(pose)} | {label} | {value_ci(m, 'distance_m', 2)} / "
                f"{value_ci(m, 'time_s', 1)} | {value_ci(m, 'error_px', 1)} | {value_ci(m, 'iou')} "
                f"| {value_ci(m, 'iou_bbox')} | {rate_ci(m, 'success')} | {rate_ci(m, 'converged')} "
                f"| {rate_ci(m, 'terminated_by_rule')} | {m['runs']} |"
            )
    lines.append(
        "\nBrackets: 95 % intervals — seeded percentile bootstrap of the mean for distance, time, "
        "error and IoU; Wilson score intervals for the rates. Success = ended on a goal rule and "
        "converged (final error within the hard rule's threshold, 40 px at 640 px width)."
    )
    return "\n".join(lines) + "\n"


def table3_vs_paper(rows: Sequence[tuple[str, str, Mapping]]) -> str:
    """The paper's simulation rows of Table 3 beside ours, per pose and mean.

    ``rows``: (label, paper role ``"teacher"`` | ``"student"``, ``metrics.json``); each role's
    paper row is shown once, before our rows of that role.
    """
    roles = list(dict.fromkeys(role for _, role, _ in rows))
    unknown = [r for r in roles if r not in PAPER_TABLE3_SIM]
    if unknown:
        raise ValueError(f"paper roles {unknown}: must be one of {sorted(PAPER_TABLE3_SIM)}")
    lines = [
        "| Pose | Method | Flight (distance m / time s) ↓ | Norm error (px) ↓ "
        "| IoU box ↑ (paper's IoU) | IoU quad ↑ | Success (arrived) | Runs |",
        "| --- | --- | --- | --- | --- | --- | --- | --- |",
    ]
    poses = ["mean"]
    if rows:
        poses = [*rows[0][2]["poses"].keys(), "mean"]
    for pose in poses:
        for role in roles:
            p = PAPER_TABLE3_SIM[role].get(pose)
            if p is not None:
                lines.append(
                    f"| {_pose_name(pose)} | paper: {role} (sim) | {p['distance_m']:.3f} / "
                    f"{p['time_s']:.3f} | {p['error_px']:.3f} | {p['iou']:.3f} | – | – | – |"
                )
            for label, r, d in rows:
                if r != role:
                    continue
                m = d["mean"] if pose == "mean" else d["poses"].get(pose)
                if m is None:
                    continue
                lines.append(
                    f"| {_pose_name(pose)} | ours: {label} | {value_ci(m, 'distance_m', 2)} / "
                    f"{value_ci(m, 'time_s', 1)} | {value_ci(m, 'error_px', 1)} "
                    f"| {value_ci(m, 'iou_bbox')} | {value_ci(m, 'iou')} | {rate_ci(m, 'success')} "
                    f"| {m['runs']} |"
                )
    return "\n".join(lines) + "\n\n" + PAPER_TABLE3_NOTE + "\n"


def status_table(docs: Sequence[Mapping], labels: Sequence[str] | None = None) -> str:
    labels = _labels(docs, labels)
    statuses = sorted({s for d in docs for s in d["mean"]["status_counts"]})
    lines = ["| Method | " + " | ".join(statuses) + " |", "| --- |" + " --- |" * len(statuses)]
    for label, d in zip(labels, docs, strict=True):
        c = d["mean"]["status_counts"]
        lines.append(f"| {label} | " + " | ".join(str(c.get(s, 0)) for s in statuses) + " |")
    return "\n".join(lines) + "\n"


def table4(doc: Mapping) -> str:
    """Per-frame latency per evaluator (paper Table 4 layout) from a ``benchmark.json``: the
    paper's own rows first, then ours with their speed-up over the paper's teacher path
    measured here (same device), then the closed-loop throughput when measured."""
    lines = [
        "| Evaluator | Device | Params | GFLOPs | Avg (ms) | Std | Median | Min | Max | FPS "
        "| × teacher_full | Peak RSS (MB) |",
        "| --- | --- | --- | --- | --- | --- | --- | --- | --- | --- | --- | --- |",
    ]
    for key, p in PAPER_TABLE4.items():
        lines.append(
            f"| paper: {p['label']} (≙ {key}) | not stated | | | {p['avg_ms']:.2f} "
            f"| {p['std_ms']:.2f} | {p['median_ms']:.2f} | {p['min_ms']:.2f} | {p['max_ms']:.2f} "
            f"| {p['fps']:.1f} | {PAPER_TABLE4['teacher_full']['avg_ms'] / p['avg_ms']:.1f}× | |"
        )
    results = doc["evaluators"]
    for name, r in results.items():
        base, _, dev = name.partition("@")
        ref = results.get(PAPER_TEACHER + (f"@{dev}" if dev else ""))
        ratio = f"{ref['avg_ms'] / r['avg_ms']:.1f}×" if ref else "–"
        lines.append(
            f"| {base} | {r.get('device', '')} | {r['params']:,} | {r['gflops']:.2f} "
            f"| {r['avg_ms']:.1f} | {r['std_ms']:.1f} | {r['median_ms']:.1f} | {r['min_ms']:.1f} "
            f"| {r['max_ms']:.1f} | {r['fps']:.1f} | {ratio} | {r.get('peak_rss_mb', '–')} |"
        )
    for device, sp in (doc.get("speedups") or {}).items():
        by_ref: dict[str, list[str]] = {}
        for k, v in sp.items():
            name, ref = k.split("_vs_", 1)
            by_ref.setdefault(ref, []).append(f"{name} {v:.1f}×")
        for ref, parts in by_ref.items():
            what = "the paper's teacher path" + (" in bf16" if ref.endswith("_bf16") else "")
            lines.append(f"\nSpeed-up over {what} ({ref}) on {device}: {', '.join(parts)}.")
    lines.append(
        "\nPaper rows: the paper's Table 4 (real 640 × 360 frames, 30 trials; its device is not "
        "stated). Ours: the same protocol on twin frames."
    )
    if doc.get("throughput"):
        lines.append("\n" + throughput_table(doc["throughput"]))
    return "\n".join(lines) + "\n"


def throughput_table(rows: Mapping[str, Mapping]) -> str:
    """Closed-loop evaluation throughput per controller (twin flights, this machine)."""
    lines = [
        "| Closed loop | Flights | Flights / min | Sim s / wall s | Wall ms / frame | Statuses |",
        "| --- | --- | --- | --- | --- | --- |",
    ]
    for name, r in rows.items():
        if "skipped" in r:
            lines.append(f"| {name} | – | – | – | – | skipped: {r['skipped']} |")
            continue
        if "error" in r:
            why = " ".join(str(r["error"]).split())[:160].replace("|", "/")
            lines.append(f"| {name} | – | – | – | – | failed: {why} |")
            continue
        st = ", ".join(f"{k} {v}" for k, v in sorted(r["statuses"].items()))
        lines.append(
            f"| {name} | {r['flights']} | {r['flights_per_min']:.2f} | {r['sim_s_per_wall_s']:.2f} "
            f"| {r['wall_ms_per_frame']:.1f} | {st} |"
        )
    return "\n".join(lines) + "\n"


def headline(rows: Sequence[tuple[str, str, Mapping | str]]) -> str:
    """Success, error and IoU of each evaluation (its mean over the poses) under the paper's row
    of the same role, so the figures that matter are read side by side.

    ``rows``: (label, paper role ``"teacher"`` | ``"student"``, ``metrics.json`` or, for an
    evaluation without results, why: ``"not run"``, ``"failed"``…); the paper's row of a role
    comes once, before ours.
    """
    lines = [
        "| Method | Success (arrived) | Norm error (px) ↓ | IoU box ↑ (paper's IoU) | IoU quad ↑ "
        "| Runs |",
        "| --- | --- | --- | --- | --- | --- |",
    ]
    for role in dict.fromkeys(role for _, role, _ in rows):
        p = PAPER_TABLE3_SIM[role]["mean"]
        lines.append(
            f"| paper: {role} (sim) | not reported | {p['error_px']:.1f} | {p['iou']:.3f} | – | – |"
        )
        for label, r, d in rows:
            if r != role:
                continue
            if isinstance(d, str):
                lines.append(f"| ours: {label} | **{d}** | – | – | – | – |")
                continue
            m = d["mean"]
            lines.append(
                f"| ours: {label} | {rate_ci(m, 'success')} | {value_ci(m, 'error_px', 1)} "
                f"| {value_ci(m, 'iou_bbox')} | {value_ci(m, 'iou')} | {m['runs']} |"
            )
    return "\n".join(lines) + "\n"


def speedup_line(bench: Mapping | str) -> str:
    """The student's speed-up over the paper's teacher path beside the paper's; ``bench`` is a
    ``benchmark.json`` or why there is none (``"not run"``…)."""
    paper = f"paper: {PAPER_STUDENT_SPEEDUP:.0f}× (its GPU)"
    what = "**Speed-up** of the student over the paper's teacher path (YOLO + splitter + IBVS)"
    if isinstance(bench, str):
        return f"{what}: ours **{bench}** (stage `benchmark`); {paper}."
    parts = []
    for device, sp in (bench.get("speedups") or {}).items():
        fp32 = sp.get("student_vs_teacher_full")
        bf16 = sp.get("student_bf16_vs_teacher_full_bf16")
        if fp32 is not None:
            parts.append(f"**{fp32:.1f}×** on {device} (fp32)")
        if bf16 is not None:
            parts.append(f"{bf16:.1f}× on {device} (bf16 against the teacher in bf16)")
    ours = ", ".join(parts) or "– (no student and teacher_full rows in benchmark.json)"
    return f"{what}, same device: ours {ours}; {paper}."
