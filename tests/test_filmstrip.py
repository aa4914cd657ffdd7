"""Filmstrips and GIFs of transitions: the view, the spreading rule and the example picking
checked against values worked out by hand, and the files they write."""

from __future__ import annotations

import numpy as np
import pytest

from motion_transition.study import filmstrip

# A three-joint stick: hip, a head 60 cm above it, a foot 90 cm below it.
PARENTS = [-1, 0, 0]


def _walker(frames: int, speed_cm: float) -> np.ndarray:
    """(T, 3, 3) the stick walking along +X at ``speed_cm`` a frame, hip 90 cm up."""
    hip = np.stack([np.arange(frames) * speed_cm, np.full(frames, 90.0), np.zeros(frames)], axis=-1)
    return np.stack([hip, hip + [0.0, 60.0, 0.0], hip - [0.0, 90.0, 0.0]], axis=1)


def test_the_view_turns_the_ground_plane_by_the_stated_azimuth():
    a = np.deg2rad(filmstrip.VIEW_AZIMUTH_DEG)
    assert filmstrip.across(np.array([10.0, 5.0, 0.0])) == pytest.approx(10.0 * np.cos(a))
    assert filmstrip.across(np.array([0.0, 5.0, 10.0])) == pytest.approx(10.0 * np.sin(a))


def test_a_strip_is_spread_by_what_the_motion_s_own_travel_leaves_to_add():
    frames = filmstrip.shown_frames(41, 10)
    assert frames["target"] == [40] and frames["context"][-1] == 9 and frames["transition"][0] == 10
    standing = _walker(41, 0.0)
    assert filmstrip.strip_spacing(standing, frames) == filmstrip.SPREAD_STEP_CM
    # By hand: shown poses span frames 6 .. 40, the hip travels 34 x 2 cm along X, seen at cos(a).
    order = frames["context"] + frames["transition"] + frames["target"]
    travel = (order[-1] - order[0]) * 2.0 * np.cos(np.deg2rad(filmstrip.VIEW_AZIMUTH_DEG))
    expected = 5.0 * round((filmstrip.SPREAD_STEP_CM - travel / (len(order) - 1)) / 5.0)
    assert filmstrip.strip_spacing(_walker(41, 2.0), frames) == expected
    assert filmstrip.strip_spacing(_walker(41, 20.0), frames) == 0.0    # a run stands apart by itself


def test_the_typical_window_of_each_group_is_the_one_nearest_its_median_travel():
    groups = ["walk", "walk", "walk", "run", "run", "wave"]
    travel = [10.0, 50.0, 40.0, 300.0, 100.0, 1.0]
    # walk: median 40 -> window 2; run: median 200, 100 and 300 tie -> the first, window 3.
    assert filmstrip.typical_windows(groups, travel) == {"walk": [2], "run": [3], "wave": [5]}


def test_the_figure_has_a_row_per_motion_and_the_gif_plays_every_other_frame(tmp_path):
    from PIL import Image

    example = filmstrip.Example("a test walk", {"ground truth": _walker(41, 2.0), "sampler": _walker(41, 2.5)}, 10, 7)
    fig = filmstrip.filmstrip_figure(example, PARENTS)
    strips = [ax for ax in fig.axes if ax.get_title(loc="left")]
    assert [ax.get_title(loc="left") for ax in strips] == ["ground truth", "sampler"]
    assert "spread" in fig.texts[-1].get_text() or any("spread" in t.get_text() for t in fig.texts)
    path = filmstrip.write_gif(tmp_path / "motion" / "walk.gif", example, PARENTS)
    with Image.open(path) as gif:
        durations = []
        for k in range(gif.n_frames):
            gif.seek(k)
            durations.append(gif.info["duration"])
    # Frames 0, 2, .. 40 at 15 fps; the last held four frames longer (one frame in the file).
    assert len(durations) == len(range(0, 41, 2))
    assert sum(durations) == pytest.approx((len(durations) + 4) * 1000 * 2 / 15, abs=10 * (len(durations) + 4))  # GIF: 1/100 s
    assert path.stat().st_size < 1_000_000


def test_example_file_names_are_plain_ascii():
    assert filmstrip.file_stem("slowed down 10×") == "slowed-down-10"
    assert filmstrip.file_stem("hand motions") == "hand-motions" and filmstrip.file_stem("×") == "example"
