"""Training curves as a reader can read them: each logged term's raw points faint behind a
running mean, the stage boundary marked, wall-clock minutes on a second axis, legends off the
data. Notebooks 01, 02 and 06 draw their loss figures with these."""

from __future__ import annotations

import numpy as np
import pandas as pd

# Ten hues that no two terms of one figure share (tab10, in order).
TERM_COLOURS = ("#1f77b4", "#ff7f0e", "#2ca02c", "#d62728", "#9467bd", "#8c564b", "#e377c2", "#7f7f7f",
                "#bcbd22", "#17becf")


def running_mean(values: pd.Series, window: int) -> pd.Series:
    """The mean of each point and the ``window - 1`` before it (fewer at the start)."""
    return values.rolling(max(1, int(window)), min_periods=1).mean()


def smoothing_window(points: int, fraction: float = 0.05) -> int:
    """A running-mean window of about ``fraction`` of the logged points (odd, at least 1)."""
    window = max(1, int(round(points * fraction)))
    return window if window % 2 else window + 1


def training_curves(ax, log: pd.DataFrame, columns, scale=None, x: str = "step", log_scale: bool = True,
                    ylabel: str = "loss", fraction: float = 0.05):
    """Draw each of ``columns`` of a training ``log`` against ``x``: its raw points faint, its
    running mean (window: :func:`smoothing_window`) as the line; ``scale``: ``{column: factor}``
    applied first (the weights a total gives its terms). Returns the window used."""
    window = smoothing_window(len(log), fraction)
    for k, column in enumerate(columns):
        values = log[column].astype(float) * (scale or {}).get(column, 1.0)
        colour = TERM_COLOURS[k % len(TERM_COLOURS)]
        ax.plot(log[x], values, color=colour, alpha=0.25, linewidth=0.7)
        ax.plot(log[x], running_mean(values, window), color=colour, linewidth=1.6, label=column)
    if log_scale:
        ax.set_yscale("log")
    ax.set_xlabel("iteration" if x == "step" else x)
    ax.set_ylabel(ylabel)
    return window


def mark_stages(ax, log: pd.DataFrame, names=None, x: str = "step"):
    """A dashed line where the log's ``stage`` changes, labelled with the stage that starts."""
    if "stage" not in log or log.empty:
        return []
    stages = log["stage"].to_numpy()
    starts = np.flatnonzero(stages[1:] != stages[:-1]) + 1
    marks = []
    for start in starts:
        at = float(log[x].iloc[start])
        ax.axvline(at, color="#57606a", linestyle="--", linewidth=0.9)
        label = (names or {}).get(int(stages[start]), f"stage {int(stages[start])}")
        ax.annotate(label, (at, 1.0), xycoords=("data", "axes fraction"), xytext=(3, -10),
                    textcoords="offset points", fontsize=7, color="#57606a")
        marks.append(at)
    return marks


def mark_resumes(ax, resumes, x: str = "step"):
    """A dotted line at each recorded resume (``training.log.read_resumes``'s entries), labelled
    at the bottom so that it does not meet :func:`mark_stages`' labels; returns the steps."""
    marks = []
    for entry in resumes:
        at = float(entry["step"])
        ax.axvline(at, color="#8250df", linestyle=":", linewidth=1.1)
        ax.annotate("resumed", (at, 0.0), xycoords=("data", "axes fraction"), xytext=(3, 3),
                    textcoords="offset points", fontsize=7, color="#8250df")
        marks.append(at)
    return marks


def resumes_sentence(resumes) -> str:
    """What a loss figure says of its resumes: where they were, and any note recorded with them."""
    if not resumes:
        return "No resume recorded: the run trained in one go, or its log predates the record of resumes."
    parts = [f"{int(e['step']):,}" + (f" ({e['note']})" if e.get("note") else "") for e in resumes]
    return f"Dotted: the run was resumed from its checkpoint at iteration {', '.join(parts)}."


def wall_clock_axis(ax, log: pd.DataFrame, x: str = "step", seconds: str = "seconds"):
    """A top axis in minutes of training, read off the log's wall-clock column (which
    resumes count on from the checkpoint's training time); None when the log has no clock."""
    if seconds not in log or len(log) < 2:
        return None
    steps, minutes = log[x].to_numpy(float), log[seconds].to_numpy(float) / 60.0
    if not np.all(np.diff(steps) > 0) or not np.all(np.diff(minutes) >= 0):
        return None

    def to_minutes(s):
        return np.interp(s, steps, minutes)

    def to_steps(m):
        return np.interp(m, minutes, steps)

    top = ax.secondary_xaxis("top", functions=(to_minutes, to_steps))
    top.set_xlabel("minutes of training", fontsize=8)
    top.tick_params(labelsize=7)
    return top


def readable_log_axis(ax, axis: str = "y"):
    """Label a log axis at 1, 2 and 5 of each decade, in plain numbers: a loss that spans less
    than a decade otherwise shows one or two labels."""
    from matplotlib import ticker

    target = ax.yaxis if axis == "y" else ax.xaxis
    target.set_major_locator(ticker.LogLocator(base=10, subs=(1.0, 2.0, 5.0)))
    target.set_major_formatter(ticker.FuncFormatter(lambda value, _: f"{value:g}"))
    target.set_minor_formatter(ticker.NullFormatter())


def compare_runs(axes, curves: pd.DataFrame, value: str = "total", fraction: float = 0.05):
    """Runs of one comparison side by side (``curves``: the rows of every run, a ``run``
    column): against wall-clock minutes on ``axes[0]`` and iterations on ``axes[1]``, each
    run's raw points faint behind its running mean, one colour per run, log loss axes labelled
    by :func:`readable_log_axis`. Returns the runs in the order drawn."""
    runs = list(dict.fromkeys(curves["run"]))
    if len(runs) > len(TERM_COLOURS):
        raise ValueError(f"{len(runs)} runs in one figure: more than its {len(TERM_COLOURS)} colours")
    for colour, run in zip(TERM_COLOURS, runs):
        log = curves[curves["run"] == run].sort_values("step")
        window = smoothing_window(len(log), fraction)
        for ax, x in zip(axes, ("minutes", "step")):
            ax.plot(log[x], log[value], color=colour, alpha=0.2, linewidth=0.6)
            ax.plot(log[x], running_mean(log[value].astype(float), window), color=colour, linewidth=1.6, label=run)
    for ax, label in zip(axes, ("wall-clock minutes of training", "iteration")):
        ax.set_yscale("log")
        readable_log_axis(ax)
        ax.set_xlabel(label)
    return runs
