"""Plots like the paper's figures: top-view trajectories (mean ± std per start pose) and the
evolution of commands and error over time (mean ± std across runs)."""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402
import pandas as pd  # noqa: E402
from matplotlib.patches import Polygon as MplPolygon  # noqa: E402
from matplotlib.patches import Rectangle  # noqa: E402
from shapely.geometry import Point  # noqa: E402
from shapely.ops import unary_union  # noqa: E402

from nser.core.io import atomic_write_bytes  # noqa: E402

SAMPLES = 100


def _save(fig, path: Path) -> Path:
    import io

    buf = io.BytesIO()
    fig.savefig(buf, format="png", dpi=130, bbox_inches="tight")
    plt.close(fig)
    return atomic_write_bytes(path, buf.getvalue())


def _colors(n: int):
    cmap = plt.get_cmap("tab10")
    return [cmap(i % 10) for i in range(n)]


def resample(df: pd.DataFrame, cols: Sequence[str], n: int = SAMPLES) -> np.ndarray:
    """Columns of one flight resampled at ``n`` points of normalised time (0 = start, 1 = landing)."""
    t = df["t"].to_numpy(float)
    s = (t - t[0]) / max(t[-1] - t[0], 1e-9)
    q = np.linspace(0, 1, n)
    return np.stack([np.interp(q, s, df[c].to_numpy(float)) for c in cols], axis=1)


def trajectories_plot(
    flights: Mapping[str, list[pd.DataFrame]],
    path: Path,
    carpet: tuple[float, float],
    car: tuple[float, float],
    goal: tuple[float, float, float],
    title: str = "",
    groups: Mapping[str, Mapping[str, list[pd.DataFrame]]] | None = None,
) -> Path:
    """Top view: carpet, car, goal; per start pose the mean path and a ± std band.

    ``groups`` (label → flights) draws several controllers on one plot (solid, dashed, ...).
    """
    groups = groups or {"": flights}
    fig, ax = plt.subplots(figsize=(7.5, 6.2))
    ax.add_patch(
        Rectangle((-carpet[0] / 2, -carpet[1] / 2), carpet[0], carpet[1], color="#e9e4d8", zorder=0)
    )
    ax.add_patch(Rectangle((-car[0] / 2, -car[1] / 2), car[0], car[1], color="#2f4f9f", zorder=3))
    ax.plot([car[0] / 2 - 0.02], [0], marker=">", color="red", ms=7, zorder=4)
    ax.plot([goal[0]], [goal[1]], marker="*", color="gold", mec="k", ms=18, zorder=6, label="goal")
    poses = list(next(iter(groups.values())).keys())
    cols = _colors(len(poses))
    styles = ["-", "--", ":", "-."]
    for gi, (label, fl) in enumerate(groups.items()):
        for pi, pose in enumerate(poses):
            runs = fl.get(pose, [])
            if not runs:
                continue
            xy = np.stack([resample(df, ["x", "y"]) for df in runs])  # (runs, n, 2)
            mean, std = xy.mean(0), xy.std(0)
            r = np.sqrt((std**2).sum(1) / 2)
            band = unary_union(
                [Point(p).buffer(max(ri, 1e-3)) for p, ri in zip(mean, r, strict=True)]
            )
            for poly in getattr(band, "geoms", [band]):
                ax.add_patch(
                    MplPolygon(
                        np.asarray(poly.exterior.coords), color=cols[pi], alpha=0.15, lw=0, zorder=1
                    )
                )
            name = pose if gi == 0 else None
            ax.plot(
                mean[:, 0],
                mean[:, 1],
                styles[gi % 4],
                color=cols[pi],
                lw=1.8,
                zorder=5,
                label=f"{name} {label}".strip() if name else None,
            )
            ax.plot(*xy[:, 0].mean(0), "o", color=cols[pi], mec="k", ms=7, zorder=6)
    if len(groups) > 1:
        for gi, label in enumerate(groups):
            ax.plot([], [], styles[gi % 4], color="k", label=label)
    ax.set_aspect("equal")
    ax.set_xlim(-carpet[0] / 2 - 0.1, carpet[0] / 2 + 0.1)
    ax.set_ylim(-carpet[1] / 2 - 0.1, carpet[1] / 2 + 0.1)
    ax.set_xlabel("x (m)  — car front →")
    ax.set_ylabel("y (m)")
    ax.grid(alpha=0.3)
    ax.legend(fontsize=7, loc="upper right", ncol=2)
    ax.set_title(title or "Top-view trajectories (mean ± std per start pose)")
    return _save(fig, path)


def evolution_plot(
    flights: Mapping[str, list[pd.DataFrame]], path: Path, title: str = "", bin_s: float = 0.25
) -> Path:
    """Commands and error norm over time from tracking start: mean ± std across runs, per pose."""
    panels = [
        ("cmd_roll", "roll (%)"),
        ("cmd_pitch", "pitch (%)"),
        ("cmd_yaw", "yaw (%)"),
        ("error_px", "error norm (px)"),
    ]
    fig, axes = plt.subplots(len(panels), 1, figsize=(8, 9), sharex=True)
    cols = _colors(len(flights))
    for pi, (pose, runs) in enumerate(flights.items()):
        if not runs:
            continue
        t_max = max(df["t"].iloc[-1] - df["t"].iloc[0] for df in runs)
        edges = np.arange(0, t_max + bin_s, bin_s)
        centres = edges[:-1] + bin_s / 2
        for ax, (col, _label) in zip(axes, panels, strict=True):
            vals = np.full((len(runs), len(centres)), np.nan)
            for ri, df in enumerate(runs):
                t = df["t"].to_numpy(float) - df["t"].iloc[0]
                idx = np.minimum((t / bin_s).astype(int), len(centres) - 1)
                v = df[col].to_numpy(float)
                sums = np.bincount(idx, weights=np.nan_to_num(v), minlength=len(centres))
                cnt = np.bincount(idx, weights=np.isfinite(v).astype(float), minlength=len(centres))
                with np.errstate(invalid="ignore", divide="ignore"):
                    vals[ri] = np.where(cnt > 0, sums / cnt, np.nan)
            with np.errstate(invalid="ignore"), np.testing.suppress_warnings() as sup:
                sup.filter(RuntimeWarning)
                mean, std = np.nanmean(vals, 0), np.nanstd(vals, 0)
            ax.plot(centres, mean, color=cols[pi], lw=1.3, label=pose)
            ax.fill_between(centres, mean - std, mean + std, color=cols[pi], alpha=0.15, lw=0)
    for ax, (_col, label) in zip(axes, panels, strict=True):
        ax.set_ylabel(label)
        ax.grid(alpha=0.3)
        ax.axhline(0, color="k", lw=0.6)
    axes[-1].set_xlabel("time since tracking start (s)")
    axes[0].legend(fontsize=7, ncol=4, loc="upper right")
    fig.suptitle(title or "Command and error evolution (mean ± std across runs)")
    return _save(fig, path)
