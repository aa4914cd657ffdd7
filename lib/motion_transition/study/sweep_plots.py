"""The sweeps' figures (notebooks 04, 05 and 07): one colour per group that no other group of
the figure shares, legends beside the data rather than on it, units on every axis, the seed
range drawn as the error bar (and said so), and small multiples where one panel would be a
tangle. The data they draw come from :mod:`sweep_results`."""

from __future__ import annotations

import numpy as np
import pandas as pd

from motion_transition.study.sweep_effects import seed_spread
from motion_transition.study.sweep_results import ROUND_LATENCIES, loss_curves

# Axis labels with units: the benchmark's and the robustness checks' figures.
UNITS = {"L2P": "L2P (z-scored positions)", "L2Q": "L2Q (quaternion distance)", "NPSS": "NPSS",
         "foot_skate": "foot skate (cm/frame)", "last_frame_to_target_cm": "end hip to target (cm)",
         "frames_late": "frames late (median)", "arrival_cm": "arrival (cm)"}
SEED_RANGE = "error bars: the range over seeds"
HELDOUT_TAG = "@heldout"


def group_colours(groups) -> dict:
    """``{group: colour}``, every group of a figure its own (up to twenty: tab20's colours, the
    strong ones first, then their light partners)."""
    import matplotlib

    palette = matplotlib.colormaps["tab20"].colors
    order = [*palette[0::2], *palette[1::2]]
    return {group: order[k % len(order)] for k, group in enumerate(dict.fromkeys(groups))}


def legend_beside(ax, title: str | None = None, fontsize: int = 7):
    """The legend to the right of the axes, off the data."""
    handles, labels = ax.get_legend_handles_labels()
    if handles:
        ax.legend(handles, labels, fontsize=fontsize, title=title, title_fontsize=fontsize, loc="upper left",
                  bbox_to_anchor=(1.01, 1.0), borderaxespad=0.0, frameon=False)


def _spread_of(table, section, metric, method):
    sub = table[(table["section"] == section) & (table["metric"] == metric) & (table["method"] == method)]
    return seed_spread(sub)


def spread_bars(ax, table, metric, section="benchmark", method="model", hue="length", reference=None,
                legend: bool = True):
    """Bars of ``metric`` per group (x), one bar per ``hue`` value ("length" or "condition"),
    at the mean over seeds with the min-max range as error bars. ``reference``: a method
    (say "interp") drawn as an extra group at the right."""
    spread = _spread_of(table, section, metric, method)
    if reference is not None:
        extra = _spread_of(table, section, metric, reference)
        extra = extra.groupby([hue], sort=False)[["mean", "min", "max"]].mean().reset_index()
        extra["group"] = reference
        spread = pd.concat([spread, extra], ignore_index=True)
    groups = list(dict.fromkeys(spread["group"]))
    hues = sorted(set(spread[hue]), key=lambda v: (isinstance(v, str), v))
    width = 0.8 / max(1, len(hues))
    colours = [c for c in group_colours(range(len(hues))).values()]
    for j, h in enumerate(hues):
        rows = spread[spread[hue] == h].set_index("group").reindex(groups)
        x = np.arange(len(groups)) + (j - (len(hues) - 1) / 2) * width
        err = np.vstack([rows["mean"] - rows["min"], rows["max"] - rows["mean"]]).clip(min=0)
        ax.bar(x, rows["mean"], width, yerr=err, capsize=2, color=colours[j],
               label=f"{h} frames" if hue == "length" else f"target {h}")
    ax.set_xticks(np.arange(len(groups)), groups, rotation=45, ha="right")
    ax.set(ylabel=UNITS.get(metric, metric), title=f"{UNITS.get(metric, metric)}, {section.replace('_', ' ')}")
    if legend:
        legend_beside(ax, SEED_RANGE.replace("error bars: ", "whiskers: "))
    return spread


def spread_lines(ax, table, metric, section="changed_duration", method="model", groups=None, training_range=(5, 30),
                 legend: bool = True):
    """``metric`` against ``length`` (frames), one line per group at the seed mean with the
    min-max range as error bars; groups drawn with distinct colours, markers and a small
    horizontal offset each, so that two groups with equal figures do not hide each other; the
    training range of transition lengths shaded."""
    spread = _spread_of(table, section, metric, method)
    names = [g for g in (groups or list(dict.fromkeys(spread["group"]))) if (spread["group"] == g).any()]
    colours = group_colours(names)
    markers = "osD^v<>phX*"
    for k, group in enumerate(names):
        rows = spread[spread["group"] == group].sort_values("length")
        err = np.vstack([rows["mean"] - rows["min"], rows["max"] - rows["mean"]]).clip(min=0)
        offset = (k - (len(names) - 1) / 2) * 0.25
        ax.errorbar(rows["length"].astype(float) + offset, rows["mean"], yerr=err, marker=markers[k % len(markers)],
                    markersize=4, capsize=2, lw=1.2, color=colours[group], label=group)
    if training_range:
        ax.axvspan(*training_range, color="0.92", zorder=0)
    ax.set(xlabel="transition length (frames)", ylabel=UNITS.get(metric, metric),
           title=f"{UNITS.get(metric, metric)}, {section.replace('_', ' ')}")
    if legend:
        legend_beside(ax, SEED_RANGE + "; grey: the trained lengths")
    return spread


def plot_loss_curves(axes, losses: pd.DataFrame, column: str = "loss", x: str = "step", window: int = 9,
                     include_heldout: bool = False):
    """One panel per length bin (``axes``: at least as many as bins): per group the mean of its
    seeds' smoothed curves, bold, and each seed faint in the same colour. Runs on the
    held-out-content split trained on other windows and are left out unless
    ``include_heldout``."""
    if not include_heldout and "group" in losses:
        losses = losses[~losses["group"].astype(str).str.endswith(HELDOUT_TAG)]
    curves = loss_curves(losses, column, x, window)
    bins = list(dict.fromkeys(curves["bin"]))
    axes = np.atleast_1d(axes)
    colours = group_colours(curves["group"])
    for ax, label in zip(axes, bins):
        part = curves[curves["bin"] == label]
        for group, runs in part.groupby("group", sort=False):
            for _, curve in runs.groupby("variant", sort=False):
                ax.plot(curve[x], curve["value"], color=colours[group], lw=0.6, alpha=0.35,
                        marker="o" if len(curve) < 30 else None, markersize=2)
            # The group's curve: its seeds' values on a common grid of x, averaged.
            grid = np.linspace(runs[x].min(), runs[x].max(), 60) if runs[x].max() > runs[x].min() else runs[x].unique()
            mean = np.mean([np.interp(grid, c[x], c["value"]) for _, c in runs.groupby("variant")], axis=0)
            ax.plot(grid, mean, color=colours[group], lw=1.8, label=f"{group} ({runs['variant'].nunique()})")
        ax.set(xlabel="iteration" if x == "step" else "training seconds", ylabel=f"{column} (rolling median)",
               yscale="log", title=f"transitions of {label}")
    if bins:
        legend_beside(axes[len(bins) - 1], "group (seeds); faint: each seed")
    for ax in axes[len(bins):]:
        ax.set_visible(False)
    return curves


def plot_losses(ax, losses, column="loss"):
    """Every variant's raw training curve on one panel, a colour per group (see
    :func:`plot_loss_curves` for the binned, smoothed comparison)."""
    colours = group_colours(losses["group"])
    for variant, log in losses.groupby("variant", sort=False):
        # A short run logs a point or two, which a bare line would not draw at all.
        ax.plot(log["step"], log[column], color=colours[log["group"].iloc[0]], lw=0.8, label=variant,
                marker="o" if len(log) < 30 else None, markersize=3)
    ax.set(xlabel="iteration", ylabel=column, yscale="log", title=f"training {column} of every variant")
    legend_beside(ax)


def plot_frontier(ax, frontier: pd.DataFrame, metric: str = "L2P@30", latency: str = "ms_per_frame_median",
                  budget_ms: float = 1.0, reference: float | None = None, reference_label: str = "interpolation",
                  seeds: pd.DataFrame | None = None):
    """Quality against latency, one point per size (labelled by its LSTM width), joined in size
    order; the per-frame budget as a vertical line. ``seeds`` (``group`` index, a ``metric``
    column per seed row) draws each size's seed range as a vertical bar. Where the median
    latency was retimed in rounds, a horizontal bar spans its fastest to its slowest round. A
    baseline's score (``reference``) far above the sizes is written in the corner rather than
    drawn, so that it does not squeeze the points into the bottom of the panel."""
    ax.plot(frontier[latency], frontier[metric], "o-", color="C0")
    if seeds is not None and metric in seeds:
        spread = seeds.groupby(level=0)[metric].agg(["min", "max"]).reindex(frontier.index)
        ax.errorbar(frontier[latency], frontier[metric], fmt="none", ecolor="C0", capsize=3,
                    yerr=[(frontier[metric] - spread["min"]).clip(lower=0), (spread["max"] - frontier[metric]).clip(lower=0)],
                    label="range over seeds")
    if latency == "ms_per_frame_median" and set(ROUND_LATENCIES) <= set(frontier.columns):
        best, worst = (frontier[column] for column in ROUND_LATENCIES)
        known = best.notna() & worst.notna()
        if known.any():
            ax.errorbar(frontier[latency][known], frontier[metric][known], fmt="none", ecolor="0.5", capsize=3,
                        xerr=[(frontier[latency] - best)[known], (worst - frontier[latency])[known]],
                        label="fastest to slowest timing round")
    for group, row in frontier.iterrows():
        ax.annotate(f"LSTM {int(row['lstm_size'])}" if np.isfinite(row["lstm_size"]) else group,
                    (row[latency], row[metric]), textcoords="offset points", xytext=(5, 5), fontsize=8)
    ax.axvline(budget_ms, color="k", ls="--", lw=1, label=f"{budget_ms:g} ms per frame")
    base = metric.split("@")[0]
    if reference is not None:
        top = float(np.nanmax(frontier[metric])) if len(frontier) else reference
        if reference <= 2 * top:
            ax.axhline(reference, color="0.5", ls=":", label=reference_label)
        else:
            ax.text(0.98, 0.97, f"{reference_label}: {reference:.3g} (off the scale)", transform=ax.transAxes,
                    ha="right", va="top", fontsize=8, color="0.3")
    # the frontier's latencies come from one CPU (size_frontier): the axis names it
    cpus = set(frontier["latency_cpu"].dropna()) - {""} if "latency_cpu" in frontier else set()
    host = f" on {cpus.pop()}" if len(cpus) == 1 else ""
    ax.set(xlabel=f"{latency.replace('ms_per_frame_', '').replace('_', ' ')} ms per frame (compact int8, batch 1, "
                  f"one thread{host})",
           ylabel=f"{UNITS.get(base, base)} at {metric.split('@')[1]} frames" if "@" in metric else metric,
           title=f"{metric} against real-time latency")
    legend_beside(ax)
