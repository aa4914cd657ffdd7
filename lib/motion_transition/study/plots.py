"""Plotting helpers shared by the study's notebooks: skeletons, animations, contact labels.

Positions follow :mod:`motion_transition.conventions` (cm, right-handed, **Y up**).
Matplotlib's 3-D axes draw their *z* axis vertically, so every 3-D helper here plots world
``X`` on the axes' x, world ``Z`` on the axes' y (the ground plane) and world ``Y`` on the
axes' z (up). Swapping two axes alone would mirror every picture (a character's left foot
would be drawn as its right), so world ``Z`` goes on the axes' y **negated**; :func:`set_view`
labels that axis with world ``Z`` values again. Inputs may be NumPy arrays or torch tensors.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import matplotlib.pyplot as plt
import numpy as np
from matplotlib import animation
from matplotlib.ticker import FuncFormatter, NullFormatter

# Hip, lower body (L) and upper body (U): three hues that stay apart for colour-blind readers.
GROUP_COLORS = {"hip": "#d62728", "lower": "#1f77b4", "upper": "#2ca02c"}
NEUTRAL_COLOR = "#444444"
GROUND_COLOR = "#bbbbbb"


def _as_numpy(x) -> np.ndarray:
    """A float64 NumPy copy of an array or a (CPU or GPU, grad or not) torch tensor."""
    if hasattr(x, "detach"):
        x = x.detach().cpu().numpy()
    return np.asarray(x, dtype=np.float64)


def joint_group_colors(skeleton) -> list[str]:
    """One colour per joint (J,): the hip, the 8 leg joints (``skeleton.lower``) and the
    rest (``skeleton.upper``) in the three colours of :data:`GROUP_COLORS`."""
    colors = [GROUP_COLORS["upper"]] * skeleton.num_joints
    for j in skeleton.lower:
        colors[j] = GROUP_COLORS["lower"]
    colors[0] = GROUP_COLORS["hip"]
    return colors


def _to_axes(positions: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """World (..., 3) Y-up coordinates -> the (x, y, z) a matplotlib 3-D axis draws, z up:
    ``(X, -Z, Y)``, a proper rotation (a plain swap of Y and Z would be a reflection)."""
    return positions[..., 0], -positions[..., 2], positions[..., 1]


@dataclass
class SkeletonArtists:
    """The matplotlib lines of one drawn skeleton, kept so an animation can move them.

    bones  : one line per joint ``j > 0``, from its parent to it (coloured as joint ``j``).
    joints : one marker line per colour, with the joint indices it shows.
    """

    parents: np.ndarray
    bones: list
    joints: list

    def update(self, positions) -> list:
        """Move the skeleton to ``positions`` (J, 3) in cm; returns the changed artists."""
        x, y, z = _to_axes(_as_numpy(positions))
        for j, line in zip(range(1, len(self.parents)), self.bones):
            p = self.parents[j]
            line.set_data_3d([x[p], x[j]], [y[p], y[j]], [z[p], z[j]])
        for line, index in self.joints:
            line.set_data_3d(x[index], y[index], z[index])
        return [*self.bones, *(line for line, _ in self.joints)]


def draw_skeleton(ax, positions, parents, colors=None, linewidth: float = 2.0, markersize: float = 3.0,
                  **kw) -> SkeletonArtists:
    """Draw one pose on a 3-D axis (``fig.add_subplot(projection="3d")``).

    positions : (J, 3) world positions in cm, Y up (drawn with Y vertical, see module docs).
    parents   : (J,) parent indices, -1 for the root.
    colors    : (J,) colour per joint (a bone takes its child's colour); one neutral colour
                when None. :func:`joint_group_colors` gives the joint-group colouring.
    kw        : passed on to the bone lines (``alpha``, ``linestyle``...).
    Returns the :class:`SkeletonArtists`, whose ``update`` re-poses the drawing.
    """
    parents = np.asarray(parents, dtype=np.int64)
    colors = list(colors) if colors is not None else [NEUTRAL_COLOR] * len(parents)
    bones = [ax.plot([], [], [], color=colors[j], linewidth=linewidth, **kw)[0] for j in range(1, len(parents))]
    joints = []
    for color in dict.fromkeys(colors):  # unique colours, in first-seen order
        index = np.asarray([j for j, c in enumerate(colors) if c == color])
        marker = ax.plot([], [], [], linestyle="", marker="o", markersize=markersize, color=color)[0]
        joints.append((marker, index))
    artists = SkeletonArtists(parents=parents, bones=bones, joints=joints)
    artists.update(positions)
    return artists


# Camera azimuths (matplotlib's ``azim``, degrees) that look at a character facing world +Z
# from its front, from its left side (+X) and from front-left.
AZIM_FRONT, AZIM_LEFT, AZIM_FRONT_LEFT = -90.0, 0.0, -50.0


def set_view(ax, center_xz, radius: float, height: float, elev: float = 15.0, azim: float = AZIM_FRONT_LEFT,
             tick_labels: bool = True) -> None:
    """Square limits around a ground point: world X and Z within ``radius`` cm of
    ``center_xz`` (2,) = (X, Z), world Y from 0 to ``height`` cm, equal scale on all three
    axes; the ground axis is labelled in world Z (see the module docstring), or not at all
    without ``tick_labels``."""
    cx, cz = float(center_xz[0]), float(center_xz[1])
    ax.set_xlim(cx - radius, cx + radius)
    ax.set_ylim(-cz - radius, -cz + radius)
    ax.set_zlim(0.0, height)
    if tick_labels:
        ax.yaxis.set_major_formatter(FuncFormatter(lambda v, _: f"{0.0 - v:g}"))
    else:
        for axis in (ax.xaxis, ax.yaxis, ax.zaxis):
            axis.set_major_formatter(NullFormatter())
    ax.set_box_aspect((2 * radius, 2 * radius, height))
    ax.view_init(elev=elev, azim=azim)


def _style_moving_axis(ax) -> None:
    """A plain 3-D axis for animation: white panes and light grid lines (which slide under a
    walking character and so show its motion); the plain background keeps each embedded
    frame small. Tick labels, which would change every frame, are left off by set_view."""
    for axis in (ax.xaxis, ax.yaxis, ax.zaxis):
        axis.set_pane_color((1.0, 1.0, 1.0, 0.0))
    ax.tick_params(length=0)


def _update_trace(trace, root_path: np.ndarray, root: np.ndarray, radius: float):
    """Show the root path (T, 3) on the ground, only within ``radius`` of the current root
    (3,) horizontally: 3-D lines are not clipped to the axis limits, so the rest would be
    drawn outside the panel."""
    inside = np.abs(root_path[:, [0, 2]] - root[[0, 2]]).max(axis=1) <= radius
    ground = np.where(inside[:, None], root_path * [1.0, 0.0, 1.0], np.nan)
    trace.set_data_3d(*_to_axes(ground))
    return trace


def _frame_indices(length: int, max_frames: int) -> np.ndarray:
    """Every ``step``-th frame of ``length`` frames, ``step`` the smallest keeping at most
    ``max_frames``; the last frame is always shown so that a transition's end is visible."""
    step = max(1, math.ceil(length / max(1, max_frames)))
    index = np.arange(0, length, step)
    if index[-1] != length - 1 and len(index) < max_frames:
        index = np.append(index, length - 1)
    return index


def animate_motions(motions: dict, parents, fps: int = 30, title: str | None = None, colors=None,
                    max_frames: int = 120, panel_size: float = 3.0, dpi: int = 72):
    """Several motions side by side, one 3-D panel each, played together.

    motions    : name -> global positions (T, J, 3) in cm (lengths may differ; a shorter
                 motion holds its last frame).
    parents    : (J,) parent indices shared by every motion.
    fps        : frame rate of the motions (30 in this study); playback keeps real time
                 when frames are skipped.
    colors     : (J,) joint colours (see :func:`draw_skeleton`).
    max_frames : at most this many animation frames: longer motions are subsampled, which
                 keeps the embedded HTML of :func:`animation_html` small.
    Every panel has the same scale and follows its own root on the ground plane, over a
    faint trace of the root's path (the part of it inside the panel). Returns a ``FuncAnimation`` whose figure is already
    closed, so a notebook shows only the animation, not also a static image.
    """
    names = list(motions)
    if not names:
        raise ValueError("animate_motions needs at least one motion")
    clips = {name: _as_numpy(motions[name]) for name in names}
    length = max(clip.shape[0] for clip in clips.values())
    # One scale for every panel: the farthest any joint gets from its root horizontally,
    # and the highest any joint gets, over all motions.
    radius = max(float(np.abs(c[..., [0, 2]] - c[:, :1, [0, 2]]).max()) for c in clips.values()) * 1.15 + 5.0
    height = max(float(c[..., 1].max()) for c in clips.values()) * 1.05 + 5.0

    fig = plt.figure(figsize=(panel_size * len(names), panel_size + 0.4), dpi=dpi)
    panels = []
    for k, name in enumerate(names):
        # A 3-D axis reads its grid style from rcParams when it is made.
        with plt.rc_context({"grid.color": "#e0e0e0", "grid.linewidth": 0.6}):
            ax = fig.add_subplot(1, len(names), k + 1, projection="3d")
        clip = clips[name]
        trace = ax.plot([], [], [], color=GROUND_COLOR, linewidth=1)[0]
        artists = draw_skeleton(ax, clip[0], parents, colors)
        ax.set_title(name, fontsize=9)
        _style_moving_axis(ax)
        panels.append((ax, clip, artists, trace))
    if title:
        fig.suptitle(title, fontsize=10)
    counter = fig.text(0.01, 0.01, "", fontsize=8, family="monospace")
    fig.subplots_adjust(left=0.0, right=1.0, bottom=0.05, top=0.85 if title else 0.92, wspace=0.0)

    def show(frame: int):
        changed = [counter]
        for ax, clip, artists, trace in panels:
            pose = clip[min(frame, len(clip) - 1)]
            set_view(ax, pose[0, [0, 2]], radius, height, tick_labels=False)
            changed += artists.update(pose)
            changed.append(_update_trace(trace, clip[:, 0], pose[0], radius))
        counter.set_text(f"frame {frame:4d} / {length - 1}")
        return changed

    frames = _frame_indices(length, max_frames)
    step = frames[1] - frames[0] if len(frames) > 1 else 1
    anim = animation.FuncAnimation(fig, show, frames=frames, interval=1000.0 * step / fps, blit=False)
    plt.close(fig)
    return anim


def animation_html(anim):
    """The animation as an interactive JavaScript player (``IPython.display.HTML``).

    Frames are embedded as images by ``to_jshtml``, so no ffmpeg is needed.
    """
    from IPython.display import HTML

    return HTML(anim.to_jshtml(default_mode="loop"))


def plot_contacts(ax, contacts, labels, fps: int | None = None, color: str = GROUP_COLORS["lower"]):
    """Foot-contact labels over time: one row per joint, filled where it is in contact.

    contacts : (T, K) 0/1 labels (features.motion_frames(...).contacts has K = 4: left foot,
               left toe, right foot, right toe).
    labels   : (K,) row names.
    fps      : when given, a secondary axis on top reads seconds.
    Returns ``ax``.
    """
    contacts = _as_numpy(contacts) > 0.5
    length, rows = contacts.shape
    for k in range(rows):
        # Runs of contact as (start, length) bars: one artist per row, not per frame.
        padded = np.concatenate(([False], contacts[:, k], [False]))
        edges = np.flatnonzero(np.diff(padded.astype(np.int8)))
        spans = [(int(s) - 0.5, int(e - s)) for s, e in zip(edges[::2], edges[1::2])]
        ax.broken_barh(spans, (k - 0.4, 0.8), facecolors=color)
    ax.set_yticks(range(rows), list(labels))
    ax.set_ylim(-0.6, rows - 0.4)
    ax.invert_yaxis()
    ax.set_xlim(-0.5, length - 0.5)
    ax.set_xlabel("frame")
    if fps:
        top = ax.secondary_xaxis("top", functions=(lambda f: f / fps, lambda s: s * fps))
        top.set_xlabel("time (s)")
    return ax
