"""The pictures of an evaluation: the landing-point diagram (thesis Fig. 5.20) and the
loop-rate study (landing error and time-to-land against loop rate). matplotlib, Agg backend."""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

import matplotlib

matplotlib.use("Agg")  # files only, never a window

import matplotlib.pyplot as plt
import numpy as np
from matplotlib.patches import Circle

from cfvision.evaluation.stats import TrialResult

# Thesis Table 5.5: the five landings, (x cm, y cm, yaw deg), in the thesis's own axes.
THESIS_LANDINGS_CM_DEG: tuple[tuple[float, float, float], ...] = (
    (-7.7, 1.0, 0.12),
    (7.3, -7.1, -10.67),
    (3.5, -3.4, 5.19),
    (-6.1, 0.5, 0.38),
    (3.6, 9.2, 1.44),
)
THESIS_MEAN_X_Y_YAW = (0.12, 0.04, -0.708)
THESIS_STD_X_Y_YAW = (5.644, 5.438, 5.301)
# The thesis's loop ran at about 10 Hz (ARCHITECTURE.md; thesis 4.3, 4.9).
THESIS_LOOP_RATE_HZ = 10.0
RING_RADII_CM = (2.5, 5.0, 7.5, 10.0)


def landing_diagram(
    results: Sequence[TrialResult], path: str | Path, title: str = "", show_thesis: bool = True
) -> Path:
    """Every landing point on a target of rings (thesis Fig. 5.20), in cm, marker frame:
    x along the marker's axis (positive away from the marker), y to the viewer's right."""
    landed = [r for r in results if r.landed]
    fig, ax = plt.subplots(figsize=(7.5, 7.5), dpi=100)
    try:
        for radius in RING_RADII_CM:
            ax.add_patch(Circle((0, 0), radius, fill=False, color="gray", lw=0.8, ls="-"))
            ax.text(radius * 0.707, radius * 0.707, f"{radius:g} cm", fontsize=7, color="gray")
        rmax = RING_RADII_CM[-1]
        for k in range(12):
            a = math.radians(30.0 * k)
            ax.plot([0, rmax * math.cos(a)], [0, rmax * math.sin(a)], color="gray", lw=0.4)
        if landed:
            x = np.array([100.0 * r.x_m for r in landed])
            y = np.array([100.0 * r.y_m for r in landed])
            ax.plot(x, y, "o", ms=4, color="tab:blue", alpha=0.7,
                    label=f"cfvision, {len(landed)} landings")  # fmt: skip
            ax.plot(x.mean(), y.mean(), "P", ms=10, color="tab:blue", mec="black",
                    label=f"mean ({x.mean():+.2f}, {y.mean():+.2f}) cm")  # fmt: skip
            far = [r for r in landed if 100.0 * r.error_m > rmax]
            for r in far:  # outside the drawn target: clip to the edge and say so
                a = math.atan2(r.y_m, r.x_m)
                ax.annotate(
                    f"#{r.index}: {100 * r.error_m:.1f} cm",
                    (rmax * math.cos(a), rmax * math.sin(a)), fontsize=7, color="tab:red",
                )  # fmt: skip
        if show_thesis:
            tx = [p[0] for p in THESIS_LANDINGS_CM_DEG]
            ty = [p[1] for p in THESIS_LANDINGS_CM_DEG]
            ax.plot(tx, ty, "s", ms=7, mfc="none", mec="tab:red", mew=1.5,
                    label="thesis Table 5.5 (5 landings)")  # fmt: skip
            for i, (px, py) in enumerate(zip(tx, ty, strict=True)):
                ax.annotate(f"P{i + 1}", (px, py), textcoords="offset points", xytext=(5, 3),
                            fontsize=7, color="tab:red")  # fmt: skip
        ax.annotate("", xy=(-rmax * 1.12, 0), xytext=(-rmax * 0.9, 0),
                    arrowprops={"arrowstyle": "->", "color": "black"})  # fmt: skip
        ax.text(-rmax * 1.12, 0.6, "marker", fontsize=8)
        lim = rmax * 1.2
        ax.set_xlim(-lim, lim)
        ax.set_ylim(-lim, lim)
        ax.set_aspect("equal")
        ax.set_xlabel("x: along the marker axis [cm] (positive: farther than the stand-off)")
        ax.set_ylabel("y: lateral [cm]")
        n = len(results)
        ax.set_title(title or f"landing points, {len(landed)}/{n} trials landed")
        ax.legend(fontsize=8, loc="lower right")
        out = Path(path)
        fig.savefig(out, bbox_inches="tight")
    finally:
        plt.close(fig)
    return out


def sweep_plot(sweep: Sequence[Mapping[str, Any]], path: str | Path, title: str = "") -> Path:
    """Landing error and time-to-land against loop rate. Each entry: `rate_hz` and a summary
    (the fields of `stats.summarise`)."""
    if not sweep:
        raise ValueError("sweep: no entries to plot")
    entries = sorted(sweep, key=lambda e: float(e["rate_hz"]))
    rate = np.array([float(e["rate_hz"]) for e in entries])

    def field(key: str, stat: str, scale: float = 1.0) -> np.ndarray[Any, Any]:
        vals = [e["summary"][key][stat] for e in entries]
        return np.array([math.nan if v is None else scale * float(v) for v in vals])

    fig, (ax_err, ax_t) = plt.subplots(2, 1, figsize=(8, 8), dpi=100, sharex=True)
    try:
        mean, p95 = field("error_m", "mean", 100), field("error_m", "p95", 100)
        mx = field("error_m", "max", 100)
        sx, sy = field("x_m", "std", 100), field("y_m", "std", 100)
        ax_err.plot(rate, mean, "o-", color="tab:blue", label="mean error")
        ax_err.plot(rate, p95, "s--", color="tab:blue", alpha=0.7, label="p95 error")
        ax_err.plot(rate, mx, "v:", color="tab:red", alpha=0.7, label="max error")
        ax_err.plot(rate, sx, "^-", color="tab:green", alpha=0.7, lw=0.8, label="std x")
        ax_err.plot(rate, sy, "<-", color="tab:olive", alpha=0.7, lw=0.8, label="std y")
        ax_err.axhline(5.0, color="gray", ls=":", lw=0.8)
        ax_err.set_ylabel("landing error [cm]")
        ax_err.set_ylim(bottom=0.0)
        for e, r in zip(entries, rate, strict=True):
            s = e["summary"]
            ax_err.annotate(f"{s['landed']}/{s['trials']}", (r, 0), textcoords="offset points",
                            xytext=(0, 4), ha="center", fontsize=7, color="gray")  # fmt: skip
        p50, p95t = field("time_to_land_s", "p50"), field("time_to_land_s", "p95")
        ax_t.plot(rate, p50, "o-", color="tab:purple", label="time to land p50")
        ax_t.plot(rate, p95t, "s--", color="tab:purple", alpha=0.7, label="p95")
        ax_t.set_ylabel("time to land [s]")
        ax_t.set_xlabel("loop rate [Hz]")
        ax_t.set_ylim(bottom=0.0)
        for ax in (ax_err, ax_t):
            ax.set_xscale("log")
            ax.set_xticks(rate)
            ax.set_xticklabels([f"{r:g}" for r in rate])
            ax.minorticks_off()
            ax.axvline(THESIS_LOOP_RATE_HZ, color="tab:red", ls="--", lw=1.0)
            ax.grid(True, alpha=0.3)
            ax.legend(fontsize=8, loc="upper right")
        ax_err.text(THESIS_LOOP_RATE_HZ * 1.03, ax_err.get_ylim()[1] * 0.92,
                    "thesis ~10 Hz", color="tab:red", fontsize=8)  # fmt: skip
        ax_err.set_title(title or "landing accuracy and time to land against loop rate")
        out = Path(path)
        fig.tight_layout()
        fig.savefig(out)
    finally:
        plt.close(fig)
    return out
