"""The loss figures' marks, against the log they are drawn from: the stage boundary where the
logged stage changes, a resume at each recorded step, minutes read off the log's clock, and the
running mean computed by hand."""

from __future__ import annotations

import matplotlib

matplotlib.use("Agg")

import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402
import pandas as pd  # noqa: E402

from motion_transition.study import training_plots  # noqa: E402

LOG = pd.DataFrame({"step": [10, 20, 30, 40, 50], "stage": [1, 1, 2, 2, 2], "loss": [4.0, 2.0, 3.0, 1.0, 2.0],
                    "seconds": [60.0, 120.0, 240.0, 300.0, 360.0]})


def test_running_mean_is_the_mean_of_each_point_and_those_before_it():
    mean = training_plots.running_mean(LOG["loss"], 3)
    assert mean.tolist() == [4.0, 3.0, 3.0, 2.0, 2.0]
    assert training_plots.smoothing_window(200, 0.05) == 11 and training_plots.smoothing_window(3) == 1


def test_stage_and_resume_marks_sit_at_their_steps():
    fig, ax = plt.subplots()
    training_plots.training_curves(ax, LOG, ["loss"])
    assert training_plots.mark_stages(ax, LOG, {2: "stage 2"}) == [30.0]
    assert training_plots.mark_resumes(ax, [{"step": 40, "seconds": 300.0}]) == [40.0]
    labels = [t.get_text() for t in ax.texts]
    assert labels == ["stage 2", "resumed"]
    plt.close(fig)


def test_the_top_axis_reads_minutes_off_the_log_clock():
    fig, ax = plt.subplots()
    top = training_plots.wall_clock_axis(ax, LOG)
    to_minutes = top._functions[0]
    assert np.allclose(to_minutes(np.array([10.0, 30.0, 35.0])), [1.0, 4.0, 4.5])
    assert training_plots.wall_clock_axis(ax, LOG.iloc[:1]) is None  # one point has no clock to read
    plt.close(fig)


def test_the_figure_says_where_the_run_resumed_or_that_none_was_recorded():
    said = training_plots.resumes_sentence([{"step": 1600, "note": "the compiled step"}, {"step": 2000}])
    assert said == "Dotted: the run was resumed from its checkpoint at iteration 1,600 (the compiled step), 2,000."
    assert training_plots.resumes_sentence([]).startswith("No resume recorded")
