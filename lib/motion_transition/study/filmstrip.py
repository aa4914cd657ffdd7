"""Transitions drawn in the paper's style: filmstrips of poses along the motion, the context, the
transition and the target each in its own colour, a ghost of the target pose, the hip's trail
and the floor; and a small GIF of the same, a file a reader can keep.

Positions follow :mod:`motion_transition.conventions` (cm, Y up). The benchmark turns every
window so that the hip faces +X at the last context frame; the strips look at it from
:data:`VIEW_AZIMUTH_DEG` around the vertical axis from the side (orthographic: across is
``X cos a + Z sin a``, up is Y), so that travel along X and the arms' sideways reach both show,
as in the paper's figures. A motion that
hardly travels (a character standing and waving) would draw its poses on top of one another:
so each pose is shifted right by what it takes for consecutive poses to stand apart, and the
caption says by how much (:func:`strip_spacing`).
"""

from __future__ import annotations

import io
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from motion_transition.util import atomic

CONTEXT_COLOUR = "#8c959f"     # grey: the frames the model is given
TRANSITION_COLOUR = "#0969da"  # blue: the frames it makes
TARGET_COLOUR = "#cf222e"      # red: the target pose (and its ghost)
FLOOR_COLOUR = "#d0d7de"
TRAIL_COLOUR = "#bf8700"       # the hip's path
# Shown poses stand about this far apart on screen (cm): a strip whose hip travels less is spread out in time.
SPREAD_STEP_CM = 45.0
VIEW_AZIMUTH_DEG = 40.0


def across(points: np.ndarray) -> np.ndarray:
    """The horizontal screen coordinate (cm) of world points (..., 3) in the strips' view."""
    a = np.deg2rad(VIEW_AZIMUTH_DEG)
    return points[..., 0] * np.cos(a) + points[..., 2] * np.sin(a)


@dataclass(frozen=True)
class Example:
    """One transition to draw: ``motions`` maps a row's name (``"ground truth"``, ``"sampler"``,
    ...) to global positions (T, J, 3) in cm, context frames first, the target frame last;
    ``context`` frames of each are given, ``T - context - 1`` generated."""

    title: str
    motions: dict
    context: int
    window: int | None = None   # the benchmark window it is, when it is one
    ghost_label: str = "target pose (ground truth)"
    # Spread the poses out in time when the motion hardly travels; False where the place of each pose
    # is the point (a target behind the character, or twice as far).
    spread: bool = True


def shown_frames(length: int, context: int, per_transition: int = 6, context_shown: int = 2) -> dict:
    """Which frames a strip draws: the last ``context_shown`` context frames (every third), about
    ``per_transition`` frames of the transition, and the target (the last frame)."""
    target = length - 1
    ctx = list(range(context - 1, max(-1, context - 1 - 3 * context_shown), -3))[::-1]
    generated = np.linspace(context, target - 1, num=min(per_transition, max(1, target - context)))
    return {"context": ctx, "transition": sorted({int(round(f)) for f in generated}), "target": [target]}


def strip_spacing(motion: np.ndarray, frames: dict) -> float:
    """The shift (cm per shown pose, a multiple of 5) that spreads a strip out in time so that
    consecutive poses stand about :data:`SPREAD_STEP_CM` apart on screen: what the hip's own
    travel between the first and last shown frames leaves to add (0 for a fast run)."""
    order = frames["context"] + frames["transition"] + frames["target"]
    hip = motion[order, 0, :]
    travel = float(abs(across(hip[-1]) - across(hip[0])))
    per_pose = travel / max(1, len(order) - 1)
    return float(5.0 * round(max(0.0, SPREAD_STEP_CM - per_pose) / 5.0))


def _segments(pose: np.ndarray, parents, shift: float) -> np.ndarray:
    """(J - 1, 2, 2) bone segments of a pose in the side view (world X, Y), shifted in X."""
    children = [j for j in range(len(parents)) if parents[j] >= 0]
    xy = np.stack([across(pose) + shift, pose[:, 1]], axis=-1)
    return np.stack([np.stack([xy[parents[j]], xy[j]]) for j in children])


def draw_strip(ax, motion: np.ndarray, parents, context: int, ghost: np.ndarray | None = None, spacing=None,
               frames=None) -> float:
    """One filmstrip of ``motion`` (T, J, 3) on ``ax``; ``ghost``: a target pose (J, 3) drawn
    dashed where the target is (the ground truth's, so that a row that misses it shows by how
    much). Returns the spacing used (0: poses at their own places)."""
    from matplotlib.collections import LineCollection

    frames = frames or shown_frames(len(motion), context)
    spacing = strip_spacing(motion, frames) if spacing is None else spacing
    order = frames["context"] + frames["transition"] + frames["target"]
    shift = {frame: k * spacing for k, frame in enumerate(order)}
    for frame in frames["context"]:
        ax.add_collection(LineCollection(_segments(motion[frame], parents, shift[frame]), colors=CONTEXT_COLOUR,
                                         linewidths=1.4))
    n = len(frames["transition"])
    for k, frame in enumerate(frames["transition"]):
        alpha = 0.45 + 0.55 * (k + 1) / max(1, n)   # later frames darker: the direction of time
        ax.add_collection(LineCollection(_segments(motion[frame], parents, shift[frame]), colors=TRANSITION_COLOUR,
                                         linewidths=1.6, alpha=alpha))
    last = frames["target"][0]
    ax.add_collection(LineCollection(_segments(motion[last], parents, shift[last]), colors=TARGET_COLOUR,
                                     linewidths=1.8))
    if ghost is not None:
        ax.add_collection(LineCollection(_segments(ghost, parents, shift[last]), colors=TARGET_COLOUR, linewidths=1.0,
                                         linestyles="dashed", alpha=0.6))
    hip = motion[:, 0, :]
    times = np.arange(len(motion))
    trail_shift = np.interp(times, order, [shift[f] for f in order])
    ax.plot(across(hip) + trail_shift, hip[:, 1], color=TRAIL_COLOUR, linewidth=0.9, alpha=0.8)
    xs = np.concatenate([across(motion[f]) + shift[f] for f in order])
    ax.axhline(0.0, color=FLOOR_COLOUR, linewidth=2.0, zorder=0)
    ax.set_xlim(xs.min() - 20.0, xs.max() + 20.0)
    ax.set_ylim(-5.0, float(motion[:, :, 1].max()) + 10.0)
    ax.set_aspect("equal")
    ax.set_xticks([])
    ax.set_yticks([])
    for side in ("top", "right", "left", "bottom"):
        ax.spines[side].set_visible(False)
    return spacing


def filmstrip_figure(example: Example, parents, row_height: float = 2.1, max_width: float = 14.0):
    """A figure with one strip per motion of ``example`` (the first row's target pose as the
    ghost in every row), a legend of the colours, and the example's title."""
    from matplotlib.figure import Figure
    from matplotlib.lines import Line2D

    names = list(example.motions)
    reference = example.motions[names[0]]
    frames = shown_frames(len(reference), example.context)
    spacing = strip_spacing(reference, frames) if example.spread else 0.0   # one for every row: rows line up
    order = frames["context"] + frames["transition"] + frames["target"]
    extent = max(float(np.ptp(np.concatenate([across(m[f]) + k * spacing for k, f in enumerate(order)])))
                 for m in example.motions.values()) + 40.0
    height = max(float(m[..., 1].max()) for m in example.motions.values()) + 15.0
    width = float(np.clip((row_height - 0.45) * extent / height + 0.6, 6.0, max_width))   # rows drawn to scale
    fig = Figure(figsize=(width, row_height * len(names) + 0.7), dpi=90)
    axes = fig.subplots(len(names), 1, squeeze=False)[:, 0]
    for ax, name in zip(axes, names):
        draw_strip(ax, example.motions[name], parents, example.context, ghost=reference[-1], spacing=spacing,
                   frames=frames)
        ax.set_title(name, loc="left", fontsize=9)
    lo = min(ax.get_xlim()[0] for ax in axes)
    hi = max(ax.get_xlim()[1] for ax in axes)
    for ax in axes:
        ax.set_xlim(lo, hi)
    handles = [Line2D([], [], color=CONTEXT_COLOUR, lw=2, label="context (given)"),
               Line2D([], [], color=TRANSITION_COLOUR, lw=2, label="transition (made)"),
               Line2D([], [], color=TARGET_COLOUR, lw=2, label="target frame"),
               Line2D([], [], color=TARGET_COLOUR, lw=1, ls="--", label=example.ghost_label),
               Line2D([], [], color=TRAIL_COLOUR, lw=1, label="hip trail")]
    fig.legend(handles=handles, loc="lower center", ncol=5 if width >= 9 else 3, frameon=False, fontsize=8)
    spread = f"\nposes spread {spacing:.0f} cm further apart per frame shown, to stand apart" if spacing else ""
    fig.suptitle(example.title + spread, fontsize=9, x=0.01, ha="left")
    fig.tight_layout(rect=(0, 0.06 if width >= 9 else 0.1, 1, 0.93))
    return fig


def write_gif(path, example: Example, parents, fps: int = 15, step: int = 2, width_px: int = 480,
              max_frames: int = 60) -> Path:
    """A GIF of ``example`` in real time: every motion side by side in the strips' view, every
    ``step``-th frame of the window (more apart for a long one, so that at most about
    ``max_frames`` are drawn), the target pose as a dashed ghost. Written whole (atomically);
    0.05-0.5 MB at the default size."""
    from matplotlib.figure import Figure
    from PIL import Image

    names = list(example.motions)
    length = len(example.motions[names[0]])
    step = max(step, -(-length // max_frames))
    ghost = example.motions[names[0]][-1]
    everything = np.concatenate([m for m in example.motions.values()])
    lo, hi = across(everything).min() - 20.0, across(everything).max() + 20.0
    top = max(190.0, float(everything[..., 1].max()) + 10.0)
    dpi = 60
    panel_height = width_px / len(names) * (top + 5.0) / (hi - lo)   # each panel drawn to scale
    fig = Figure(figsize=(width_px / dpi, (panel_height + 24) / dpi), dpi=dpi)
    axes = fig.subplots(1, len(names), squeeze=False)[0]
    fig.subplots_adjust(left=0.01, right=0.99, bottom=0.02, top=0.9, wspace=0.05)
    images = []
    for frame in list(range(0, length, step)) + [length - 1] * 4:   # hold the last frame a moment
        for ax, name in zip(axes, names):
            ax.clear()
            motion = example.motions[name]
            colour = CONTEXT_COLOUR if frame < example.context else (TARGET_COLOUR if frame == length - 1
                                                                      else TRANSITION_COLOUR)
            from matplotlib.collections import LineCollection
            ax.add_collection(LineCollection(_segments(ghost, parents, 0.0), colors=TARGET_COLOUR, linewidths=0.8,
                                             linestyles="dashed", alpha=0.5))
            ax.add_collection(LineCollection(_segments(motion[frame], parents, 0.0), colors=colour, linewidths=1.8))
            ax.plot(across(motion[: frame + 1, 0]), motion[: frame + 1, 0, 1], color=TRAIL_COLOUR, linewidth=0.8)
            ax.axhline(0.0, color=FLOOR_COLOUR, linewidth=2.0, zorder=0)
            ax.set_xlim(lo, hi)
            ax.set_ylim(-5.0, top)
            ax.set_aspect("equal")
            ax.set_axis_off()
            ax.set_title(f"{name}  {frame - example.context + 1:+d}" if frame >= example.context else
                         f"{name}  context", fontsize=8)
        buffer = io.BytesIO()
        fig.savefig(buffer, format="png")
        images.append(Image.open(io.BytesIO(buffer.getvalue())).convert("P", palette=Image.Palette.ADAPTIVE, colors=32))
    out = io.BytesIO()
    images[0].save(out, format="GIF", save_all=True, append_images=images[1:], duration=int(1000 * step / fps),
                   loop=0, optimize=True)
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    atomic.write_bytes(path, out.getvalue())
    return path


def typical_windows(groups, travel, per_group: int = 1) -> dict:
    """``{group: [window]}``: for each content group, the window(s) whose hip travel over the
    transition is nearest the group's median: a typical example, picked by rule, not by eye
    or at random. ``groups`` (N,) group names, ``travel`` (N,) cm."""
    groups, travel = np.asarray(groups), np.asarray(travel, dtype=float)
    picked = {}
    for group in dict.fromkeys(groups.tolist()):   # the order groups first appear in
        members = np.flatnonzero(groups == group)
        median = np.median(travel[members])
        picked[group] = members[np.argsort(np.abs(travel[members] - median), kind="stable")[:per_group]].tolist()
    return picked


def _interpolated(bench, q, p, n_frames: int) -> np.ndarray:
    """Global positions (n_frames, J, 3) of Interpolation's transition of one query (q, p: (1, T, ...))."""
    from motion_transition.data.skeleton import forward_kinematics_quat
    from motion_transition.evaluation.benchmark import BASELINES

    iq, ip = BASELINES["interp"](q, p, bench.context, n_frames)
    return forward_kinematics_quat(np.asarray(iq, np.float64), np.asarray(ip, np.float64), bench.skeleton.offsets,
                                   bench.skeleton.parents)[1][0]


def benchmark_example(generator, bench, window: int, n_frames: int = 30, title: str | None = None) -> Example:
    """The ``n_frames`` transition of benchmark window ``window`` (its context, then its frame
    ``context + n_frames`` as the target) by the ground truth, ``generator`` (a
    :class:`~motion_transition.inference.transition.TransitionGenerator`) and Interpolation."""
    C = bench.context
    q, p = bench.local_quats[window:window + 1], bench.root_positions[window:window + 1]
    made = generator.generate_transition((q[:, :C], p[:, :C]), (q[:, C + n_frames], p[:, C + n_frames]), n_frames)
    truth = bench.global_positions[window, : C + n_frames + 1]
    interpolated = _interpolated(bench, q, p, n_frames)
    motions = {"ground truth": truth,
               "sampler": np.concatenate((truth[:C], made["global_positions"][0], truth[-1:])),
               "interpolation": np.concatenate((truth[:C], interpolated, truth[-1:]))}
    return Example(title or f"window {window} ({bench.contents[window]}), {n_frames} frames", motions, C, int(window))


def content_examples(generator, bench, n_frames: int = 30, groups=None) -> dict:
    """``{group: Example}``: one typical window per content group of the benchmark
    (:func:`typical_windows` on the hip's travel over the transition; ``groups`` maps a clip's
    content to its group, by default the benchmark's own ``content_group``)."""
    from motion_transition.evaluation.benchmark import content_group

    C = bench.context
    group_of = groups or content_group
    names = [group_of(c) for c in bench.contents]
    travel = np.linalg.norm(bench.root_positions[:, C + n_frames, [0, 2]] - bench.root_positions[:, C - 1, [0, 2]],
                            axis=-1)
    picked = typical_windows(names, travel)
    return {group: benchmark_example(generator, bench, windows[0], n_frames,
                                     f"{group}: window {windows[0]} ({bench.contents[windows[0]]}), the group's typical "
                                     f"hip travel, {n_frames} frames")
            for group, windows in picked.items()}


def changed_query_example(generator, bench, window: int, duration: int, factor: float = 1.0, n_frames: int = 30,
                          title: str = "") -> Example:
    """A query the data does not answer, drawn for the sampler and Interpolation: window
    ``window``'s ``n_frames`` target asked for in ``duration`` frames, its root moved along the
    ground to ``factor`` times its offset from the last context frame (2: twice as far; -1: as
    far behind). No ground truth exists for it; the ghost is the moved target pose."""
    from motion_transition.evaluation.experiments import changed_query

    C = bench.context
    offset = bench.root_positions[window, C + n_frames] - bench.root_positions[window, C - 1]
    offset[1] = 0.0
    shift = (offset * (factor - 1.0))[None]
    q, p = changed_query(bench, duration, n_frames, root_shift=shift, index=[window])
    made = generator.generate_transition((q[:, :C], p[:, :C]), (q[:, C + duration], p[:, C + duration]), duration)
    target_pose = bench.global_positions[window, C + n_frames] + shift[0]
    context = bench.global_positions[window, :C]
    interpolated = _interpolated(bench, q, p, duration)
    motions = {"sampler": np.concatenate((context, made["global_positions"][0], target_pose[None])),
               "interpolation": np.concatenate((context, interpolated, target_pose[None]))}
    return Example(title or f"window {window}: its {n_frames}-frame target at {factor:g}× the distance, in "
                            f"{duration} frames", motions, C, int(window), ghost_label="the target asked for",
                   spread=factor == 1.0)


# The queries the paper's robustness claims are about (spec section 5, Table 7 and the video):
# the target twice as far, behind the character, the transition squeezed, and slowed down.
FAILURE_QUERIES = (("target twice as far", 30, 2.0), ("target behind", 30, -1.0), ("squeezed into 5 frames", 5, 1.0),
                   ("slowed down 10×", 300, 1.0))


def failure_examples(generator, bench, window: int, n_frames: int = 30, queries=FAILURE_QUERIES) -> dict:
    """``{name: Example}`` of :data:`FAILURE_QUERIES` on one window (:func:`changed_query_example`)."""
    return {name: changed_query_example(generator, bench, window, duration, factor, n_frames,
                                        f"{name}: window {window} ({bench.contents[window]}), the {n_frames}-frame "
                                        f"target at {factor:g}× its distance, asked in {duration} frames")
            for name, duration, factor in queries}


def file_stem(name: str) -> str:
    """``name`` as a file name of ASCII letters, digits and hyphens ("slowed down 10×" ->
    "slowed-down-10")."""
    import re

    return re.sub(r"[^a-z0-9]+", "-", name.lower()).strip("-") or "example"
