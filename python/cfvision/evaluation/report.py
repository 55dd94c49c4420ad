"""The pictures of an evaluation: the landing-point diagram (thesis Fig. 5.20) and the
sweeps (landing error and time to land against a swept key, the loop rate among them).
matplotlib, Agg backend."""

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


def sweep_plot(
    points: Sequence[Mapping[str, Any]],
    path: str | Path,
    *,
    keys: Sequence[str],
    title: str = "",
    xlabel: str = "",
    log_x: bool = False,
    reference: tuple[float, str] | None = None,
) -> Path:
    """Landing error and time to land against the first key's value, with their spread: one
    line per combination of the other keys' values. Each point: `values` (key -> value) and
    `summary` (the fields of `stats.summarise`). Error: the mean, a band of one standard
    deviation either side, the p95 dashed; time to land: the median, the band up to the p95.
    `reference`: an x value and its label, drawn as a vertical line (the thesis's loop rate)."""
    if not points:
        raise ValueError("sweep: no points to plot")
    if not keys:
        raise ValueError("keys: name the swept keys")
    first, others = keys[0], list(keys[1:])
    xs_given = list(dict.fromkeys(p["values"][first] for p in points))
    numeric = all(isinstance(v, int | float) and not isinstance(v, bool) for v in xs_given)
    xs_given = sorted(xs_given) if numeric else xs_given
    # Numbers in their order; an axis of their values only if all are finite (`inf` is a
    # value a sweep may take: "no limit"), else evenly spaced as labels are.
    numeric_axis = numeric and all(math.isfinite(v) for v in xs_given)
    position = {v: (float(v) if numeric_axis else float(i)) for i, v in enumerate(xs_given)}
    series: dict[tuple[Any, ...], list[Mapping[str, Any]]] = {}
    for p in points:
        series.setdefault(tuple(p["values"][k] for k in others), []).append(p)

    def stat(group: Sequence[Mapping[str, Any]], key: str, name: str, scale: float) -> Any:
        vals = [g["summary"][key][name] for g in group]
        return np.array([math.nan if v is None else scale * float(v) for v in vals])

    fig, (ax_err, ax_t) = plt.subplots(2, 1, figsize=(8, 8), dpi=100, sharex=True)
    try:
        colours = plt.rcParams["axes.prop_cycle"].by_key()["color"]
        for n, (other, group) in enumerate(series.items()):
            group = sorted(group, key=lambda g: position[g["values"][first]])
            x = np.array([position[g["values"][first]] for g in group])
            c = colours[n % len(colours)]
            name = ", ".join(f"{k} = {v}" for k, v in zip(others, other, strict=True))
            mean, std = stat(group, "error_m", "mean", 100), stat(group, "error_m", "std", 100)
            ax_err.plot(x, mean, "o-", color=c, label=f"{name + ': ' if name else ''}mean error")
            ax_err.fill_between(x, np.maximum(mean - std, 0.0), mean + std, color=c, alpha=0.2)
            ax_err.plot(x, stat(group, "error_m", "p95", 100), "s--", color=c, alpha=0.7,
                        label="p95 error" if not name else None)  # fmt: skip
            p50, p95 = (
                stat(group, "time_to_land_s", "p50", 1),
                stat(group, "time_to_land_s", "p95", 1),
            )
            ax_t.plot(x, p50, "o-", color=c, label=f"{name + ': ' if name else ''}time to land p50")
            ax_t.fill_between(x, p50, p95, color=c, alpha=0.2)
            ax_t.plot(x, p95, "s--", color=c, alpha=0.7, label="p95" if not name else None)
            if len(series) == 1:
                for g, xi in zip(group, x, strict=True):
                    s = g["summary"]
                    ax_err.annotate(f"{s['landed']}/{s['trials']}", (xi, 0), fontsize=7,
                                    textcoords="offset points", xytext=(0, 4), ha="center",
                                    color="gray")  # fmt: skip
        ax_err.axhline(5.0, color="gray", ls=":", lw=0.8)
        ax_err.set_ylabel("landing error [cm] (band: +-1 std)")
        ax_err.set_ylim(bottom=0.0)
        ax_t.set_ylabel("time to land [s] (band: p50 to p95)")
        ax_t.set_xlabel(xlabel or first)
        ax_t.set_ylim(bottom=0.0)
        ticks = [position[v] for v in xs_given]
        for ax in (ax_err, ax_t):
            log = log_x and numeric_axis and min(ticks) > 0.0
            if log:
                ax.set_xscale("log")
                margin = (max(ticks) / min(ticks)) ** 0.08 * 1.1 if len(ticks) > 1 else 2.0
                ax.set_xlim(min(ticks) / margin, max(ticks) * margin)
            else:  # a margin either side, also with one point or no data drawn
                span = (max(ticks) - min(ticks)) or 1.0
                ax.set_xlim(min(ticks) - 0.08 * span, max(ticks) + 0.08 * span)
            ax.set_xticks(ticks)
            ax.set_xticklabels([f"{v:g}" if isinstance(v, float) else str(v) for v in xs_given])
            ax.minorticks_off()
            lo, hi = ax.get_xlim()
            if reference is not None and lo <= reference[0] <= hi:
                ax.axvline(reference[0], color="tab:red", ls="--", lw=1.0)
            ax.grid(True, alpha=0.3)
            ax.legend(fontsize=8, loc="upper right")
        if reference is not None and lo <= reference[0] <= hi:
            ax_err.text(reference[0] * 1.03, ax_err.get_ylim()[1] * 0.92, reference[1],
                        color="tab:red", fontsize=8)  # fmt: skip
        ax_err.set_title(title or f"landing accuracy and time to land against {first}")
        out = Path(path)
        fig.tight_layout()
        fig.savefig(out)
    finally:
        plt.close(fig)
    return out
