"""The pipeline's report: one markdown page and one self-contained HTML page (images inline).

It opens with the headline (success, error and IoU of the teacher and the student beside the
paper's Table 3, and the student's speed-up beside the paper's), then the trajectory and
evolution plots, then the long tables: perception quality, paper Table 3 per pose (with 95 %
intervals, then beside the paper's own rows), the shifted domain (zero-shot vs fine-tuned), paper
Table 4 (latencies), the command bounds (paper Table 1 of the labels), the stages (status, time,
folder; those not run marked so) and the configuration.
"""

from __future__ import annotations

import base64
import html
import os
import re
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

from nser.core.io import read_json
from nser.report import tables


def _fmt(x: Any, nd: int = 3) -> str:
    return "–" if x is None else f"{x:.{nd}f}" if isinstance(x, float) else str(x)


def _read(folder: Path, name: str) -> Any:
    f = folder / name
    return read_json(f) if f.is_file() else None


def _perception(outputs: Mapping[str, Mapping[str, Any]]) -> list[str]:
    lines = []
    y = outputs.get("train_yolo")
    if y and y.get("held_out"):
        h = y["held_out"]
        lines.append(
            f"- YOLO11n-seg, held-out twin frames ({h.get('frames')}): car-mask IoU "
            f"**{_fmt(h.get('mask_iou'))}** at the 0.75 gate (on detected frames "
            f"{_fmt(h.get('mask_iou_detected'))}), detection rate {_fmt(h.get('detection_rate'))}."
        )
    s = outputs.get("train_splitter")
    if s and s.get("held_out"):
        h = s["held_out"]
        lines.append(
            f"- Mask splitter, held-out twin frames: per-part IoU front "
            f"**{_fmt(h.get('iou_front'))}**, back **{_fmt(h.get('iou_back'))}**."
        )
    st = outputs.get("train_student")
    if st and st.get("metrics"):
        m = st["metrics"]
        lines.append(
            f"- Student (validation runs): MAE {_fmt(m.get('val/mae_pcmd'), 2)} PCMD % "
            f"(roll {_fmt(m.get('val/mae_pcmd_roll'), 2)}, pitch {_fmt(m.get('val/mae_pcmd_pitch'), 2)}, "
            f"yaw {_fmt(m.get('val/mae_pcmd_yaw'), 2)}) after {st.get('epochs')} epochs."
        )
    dg = outputs.get("dagger")
    if dg and dg.get("rounds"):
        rounds = dg["rounds"]
        frames = sum(int(r.get("labelled") or 0) for r in rounds)
        lines.append(
            f"- DAgger: {len(rounds)} round(s), {frames} frames of flights the student flew "
            "(the teacher by blocks), labelled by the teacher; the student evaluated below is "
            "the last round's."
        )
    return lines


# the pipeline's evaluation stages and their labels: the twin suite, then the shifted domain
TWIN_EVALS = (
    ("eval_teacher_oracle", "NSER-IBVS teacher (oracle perception)"),
    ("eval_teacher_learned", "NSER-IBVS teacher (YOLO + splitter)"),
    ("eval_student", "Student"),
)
SHIFTED_EVALS = (
    ("eval_shifted_zero_shot", "Student zero-shot (sim only)"),
    ("eval_shifted_finetuned", "Student fine-tuned on the shifted domain"),
)
EVAL_STAGES = (*TWIN_EVALS, *SHIFTED_EVALS)


def _docs(outputs, names: Sequence[tuple[str, str]]) -> tuple[list[dict], list[str]]:
    docs, labels = [], []
    for stage, label in names:
        o = outputs.get(stage)
        doc = _read(Path(o["dir"]), "metrics.json") if o else None
        if doc:
            docs.append(doc)
            labels.append(label)
    return docs, labels


def _heldout(outputs: Mapping[str, Mapping[str, Any]], report_dir: Path, images: list) -> list[str]:
    """Perception on the second renderer's held-out frames (stage ``eval_heldout``), if run."""
    h = outputs.get("eval_heldout")
    if not h:
        return []
    r = outputs.get("render_heldout") or {}
    thr = h.get("keypoint_threshold_px_at_640", 10)
    md = [
        "",
        "## Held-out frames of a second renderer (Blender Cycles)",
        "",
        f"{h.get('frames')} frames of the twin's scene rendered by Blender (`{r.get('run_dir', '')}`;"
        " path-traced light, a carpet training never saw), scored against Blender's own ground truth"
        + (
            f" (which agrees with the twin's at the same poses to a mask IoU of "
            f"{_fmt(r['twin_mask_iou'])})."
            if r.get("twin_mask_iou") is not None
            else "."
        ),
        "",
        "| detection rate | box IoU | mask IoU | keypoint error (px, median) | "
        f"keypoints within {thr} px |",
        "| --- | --- | --- | --- | --- |",
        f"| {_fmt(h.get('detection_rate'))} | {_fmt(h.get('box_iou'))} | "
        f"{_fmt(h.get('mask_iou'))} | {_fmt(h.get('keypoint_error_px_median'), 1)} | "
        f"{_fmt(h.get('keypoint_within_rate'))} |",
        "",
    ]
    sheet = h.get("worst_frames_png")
    if sheet and Path(sheet).is_file():
        rel = os.path.relpath(sheet, report_dir)
        md += ["Worst frames:", "", f"![held-out worst frames]({rel})", ""]
        images.append(Path(sheet))
    return md


def _why_missing(stage: str, outputs: Mapping, status: Mapping[str, str]) -> str | None:
    """Why a stage has no results: its record's status (failed, skipped) or "not run"."""
    if outputs.get(stage):
        return None
    return status.get(stage) if status.get(stage) in ("failed", "skipped") else "not run"


def _headline(outputs: Mapping, status: Mapping[str, str]) -> list[str]:
    rows: list[tuple[str, str, Any]] = []
    for stage, label in TWIN_EVALS:
        role = "student" if stage == "eval_student" else "teacher"
        why = _why_missing(stage, outputs, status)
        doc = None if why else _read(Path(outputs[stage]["dir"]), "metrics.json")
        rows.append((label, role, doc or f"{why or 'no metrics.json'} (stage `{stage}`)"))
    b = outputs.get("benchmark")
    bench = _read(Path(b["dir"]), "benchmark.json") if b else None
    return [
        "## Headline",
        "",
        "The twin's 8-pose suites (mean over the poses; brackets: 95 % intervals) beside the "
        "paper's Table 3 (simulation); the definitions are under the per-pose tables below.",
        "",
        tables.headline(rows),
        tables.speedup_line(bench or _why_missing("benchmark", outputs, status) or "no file"),
    ]


def _plots(outputs: Mapping, report_dir: Path, images: list[Path]) -> list[str]:
    """The goal view, then each evaluation's trajectories beside its evolution."""
    md: list[str] = []
    for stage, label in (("goal", "Goal view"), *EVAL_STAGES):
        o = outputs.get(stage)
        if not o:
            continue
        names = ("goal.png",) if stage == "goal" else ("trajectories.png", "evolution.png")
        files = [Path(o["dir"]) / n for n in names if (Path(o["dir"]) / n).is_file()]
        if files:
            md += [f"### {label} (`{stage}`)", ""]
            md += [
                " ".join(f"![{stage} {f.stem}]({os.path.relpath(f, report_dir)})" for f in files)
            ]
            md.append("")
            images += files
    return ["", "## Trajectories and evolution", "", *md] if md else []


def _folder(d: str, report_dir: Path) -> str:
    if not d:
        return "–"
    rel = os.path.relpath(d, report_dir)
    return f"`{d if rel.startswith('..') else rel}`"


def _stages(stages: list[dict[str, Any]], planned: Sequence[tuple[str, str]], report_dir: Path):
    """Every stage of the pipeline, those that did not run marked "not run"."""
    done = {s["name"] for s in stages}
    rows = [
        *stages,
        *({"name": n, "status": "not run", "what": w} for n, w in planned if n not in done),
    ]
    order = {n: i for i, (n, _) in enumerate(planned)}
    rows.sort(key=lambda s: order.get(s["name"], len(order)))
    md = [
        "",
        "## Stages",
        "",
        "| # | Stage | Status | Time (min) | Folder | What |",
        "| --- | --- | --- | --- | --- | --- |",
    ]
    for i, s in enumerate(rows, 1):
        minutes = s.get("minutes")
        status = (
            s["status"] if s["status"] in ("ran", "cached", "resumed") else f"**{s['status']}**"
        )
        md.append(
            f"| {i} | {s['name']} | {status} | {'–' if minutes is None else f'{minutes:.1f}'} "
            f"| {_folder(s.get('dir', ''), report_dir)} | {s['what']} |"
        )
    return md


def build_markdown(
    outputs: Mapping[str, Mapping[str, Any]],
    stages: list[dict[str, Any]],
    meta: Mapping[str, Any],
    config_yaml: str,
    report_dir: Path,
    planned: Sequence[tuple[str, str]] = (),
) -> tuple[str, list[Path]]:
    """The report text and the images it links (paths relative to ``report_dir``).

    It opens with the headline (our means and speed-up beside the paper's), then the plots,
    then the long tables. ``planned``: every stage of the pipeline as (name, what); those
    without a record in ``stages`` are listed as not run.
    """
    status = {s["name"]: s["status"] for s in stages}
    md: list[str] = [f"# nser pipeline report — {meta['name']}", ""]
    md += [
        f"Machine: {meta['machine'].get('cpu')} ({meta['machine'].get('cpu_count')} cores), "
        f"{meta['device']}; git {meta.get('git_commit') or 'unknown'}; preset `{meta['preset']}`; "
        f"finished {meta['finished']}; total stage time {meta['total_min']:.1f} min "
        f"(this invocation {meta['run_min']:.1f} min).",
        "",
        *_headline(outputs, status),
    ]
    images: list[Path] = []
    md += _plots(outputs, report_dir, images)
    lines = _perception(outputs)
    if lines:
        md += ["", "## Perception and distillation", "", *lines]
    docs, labels = _docs(outputs, TWIN_EVALS)
    if docs:
        md += ["", "## Closed loop in the twin, per pose (paper Table 3 layout)", ""]
        md += [
            tables.table3(docs, labels),
            "Flight statuses:",
            "",
            tables.status_table(docs, labels),
        ]
        paper_rows = [
            (label, "student" if d["controller"] == "student" else "teacher", d)
            for d, label in zip(docs, labels, strict=True)
        ]
        md += [
            "",
            "## Beside the paper's Table 3 (simulation)",
            "",
            tables.table3_vs_paper(paper_rows),
        ]
    sdocs, slabels = _docs(outputs, SHIFTED_EVALS)
    if sdocs:
        md += [
            "",
            "## Shifted domain (`sim=twin_shifted`, the stand-in for real flights)",
            "",
            "Not real data: the twin with another carpet and lighting, sensor noise, blur, a colour "
            "cast and lens distortion.",
            "",
            tables.table3(sdocs, slabels),
        ]
        for d, label in zip(sdocs, slabels, strict=True):
            m = d["mean"]
            md.append(
                f"- {label}: success {tables.rate_ci(m, 'success')}, converged "
                f"{tables.rate_ci(m, 'converged')}, error {tables.value_ci(m, 'error_px', 1)} px."
            )
    md += _heldout(outputs, report_dir, images)
    b = outputs.get("benchmark")
    bench = _read(Path(b["dir"]), "benchmark.json") if b else None
    if bench:
        md += ["", "## Latency (paper Table 4 protocol)", "", tables.table4(bench)]
        md.append(
            f"{bench['trials']} timed passes over {len(bench['frames'])} frames at "
            f"{bench['resolution'][0]}×{bench['resolution'][1]} after {bench['warmup_passes']} "
            f"warm-up passes; device: {bench['device']}."
        )
    lab = outputs.get("label")
    if lab and (Path(lab["dir"]) / "bounds.md").is_file():
        md += ["", "## Command bounds of the teacher labels (paper Table 1)", ""]
        md.append((Path(lab["dir"]) / "bounds.md").read_text().strip())
    md += _stages(stages, planned, report_dir)
    md += ["", "## Configuration", "", "```yaml", config_yaml.strip(), "```", ""]
    md += ["Stage commands:", "", "```bash"]
    md += [s["command"] for s in stages if s.get("command")]
    md += ["```", ""]
    return "\n".join(md) + "\n", images


_IMG = re.compile(r'<img alt="([^"]*)" src="([^"]+)"\s*/?>')
_INTERVAL = re.compile(r"\[(-?[\d.]+), (-?[\d.]+)\]")
_PERCENT = re.compile(r"(\d) %")


def to_html(markdown_text: str, title: str, base_dir: Path) -> str:
    """Self-contained HTML: the markdown rendered, PNG images inlined as data URIs."""
    import markdown

    body = markdown.markdown(markdown_text, extensions=["tables", "fenced_code"])

    def inline(m: re.Match) -> str:
        p = Path(base_dir) / html.unescape(m.group(2))
        if not p.is_file():
            return m.group(0)
        data = base64.b64encode(p.read_bytes()).decode()
        return f'<img alt="{m.group(1)}" src="data:image/png;base64,{data}" />'

    body = _IMG.sub(inline, body)
    body = "".join(
        part
        if part.startswith("<pre>")
        else _PERCENT.sub(r"\1&nbsp;%", _INTERVAL.sub(r"[\1,&nbsp;\2]", part)).replace(
            "not run", "not&nbsp;run"
        )
        for part in re.split(r"(<pre>.*?</pre>)", body, flags=re.S)
    )  # a cell wraps between a figure and its interval, never inside "[lo, hi]", "100 %", "not run"
    # a wide table scrolls in its own box instead of widening the page
    body = body.replace("<table>", '<div class="wide"><table>').replace(
        "</table>", "</table></div>"
    )
    style = (
        "body{font-family:sans-serif;max-width:1200px;margin:2em auto;padding:0 1em}"
        ".wide{overflow-x:auto}table{border-collapse:collapse;margin:1em 0}"
        "td,th{border:1px solid #ccc;padding:3px 8px}tr:nth-child(even){background:#fafafa}"
        "td code{word-break:break-all}code,pre{background:#f4f4f4}pre{padding:1em;overflow:auto}"
        # an evaluation's two plots side by side; a lone image (the goal view) at full width
        "img{max-width:100%;vertical-align:top}p>img{max-width:49%}p>img:only-child{max-width:100%}"
    )
    return (
        f"<!doctype html><html><head><meta charset='utf-8'><title>{html.escape(title)}</title>"
        f"<style>{style}</style></head><body>{body}</body></html>\n"
    )
