"""Reports read like a paper: the result card first, no code, no stderr between the figures,
nothing fetched from the internet, and an index that is the study's front page."""

from __future__ import annotations

import json
import re

import nbformat

from motion_transition.study import cards, reports


def _notebook():
    nb = nbformat.v4.new_notebook()
    title = nbformat.v4.new_markdown_cell("# 99 · A study of something\n\nA long introduction to it.")
    work = nbformat.v4.new_code_cell("x = 1")
    work.outputs = [nbformat.v4.new_output("stream", name="stderr",
                                           text="W1223 hit config.recompile_limit (8)\n"),
                    nbformat.v4.new_output("stream", name="stdout", text="trained\n")]
    card = nbformat.v4.new_code_cell("card = show_card(out, ...)", metadata={"tags": [cards.CARD_TAG]})
    card.outputs = [nbformat.v4.new_output("display_data", data={"text/html": cards.card_html(
        cards.card("Is it good?", "Yes, by a finding.", [("L2P@30", "1.24")], [("L2P ≤ 0.4", "met", "0.397")],
                   "2,000 iterations"))})]
    nb.cells = [title, work, card]
    return nb


def test_the_card_moves_after_the_title_and_stderr_is_gathered_at_the_end():
    nb = cards.card_first(reports.split_title(_notebook()))  # as publishing orders a report
    assert [c.cell_type for c in nb.cells] == ["markdown", "code", "markdown", "code"]
    assert cards.CARD_TAG in nb.cells[1].metadata["tags"]
    page = reports.render_html(nb, "99_something")
    card_at, work_at = page.index("Yes, by a finding."), page.index("trained")
    assert card_at < work_at  # the answer before the work
    # ... and before the introduction, right under the title.
    assert page.index("A study of something") < card_at < page.index("A long introduction")
    assert "x = 1" not in page  # no code
    # The stderr line is out of the cell, in one folded note at the end, said in words.
    assert page.index("recompile") > work_at and "ran eager" in page and "<details>" in page
    assert 'data-mime-type="application/vnd.jupyter.stderr"' not in page


def test_a_report_loads_nothing_from_the_internet():
    nb = nbformat.v4.new_notebook()
    player = nbformat.v4.new_code_cell("anim")
    player.outputs = [nbformat.v4.new_output("display_data", data={"text/html": (
        '<link rel="stylesheet" href="https://maxcdn.bootstrapcdn.com/font-awesome/4.4.0/css/font-awesome.min.css">'
        '<button><i class="fa fa-play"></i></button><a href="https://arxiv.org/abs/2205.02540">the paper</a>')})]
    nb.cells = [nbformat.v4.new_markdown_cell("# Title"), player]
    page = reports.render_html(nb, "t")
    assert not re.search(r"<(script|link)[^>]*(src|href)=[\"']https?://", page, re.I)
    assert not re.search(r"import\([\"']https?://", page)
    assert ".fa-play:before" in page  # the player's icon drawn without its web font
    assert 'href="https://arxiv.org/abs/2205.02540"' in page  # a link to read is not a resource


def test_the_index_shows_each_report_with_its_card_and_training_apart_from_execution(tmp_path):
    data = tmp_path / "02_sampler_data"
    data.mkdir()
    (tmp_path / "02_sampler.html").write_text("<html><h1>02 · The sampler</h1></html>")
    (tmp_path / "03_evaluation.html").write_text("<html><h1 id='x'>03 · How good is it?¶</h1></html>")
    (tmp_path / "03_evaluation_data").mkdir()
    cards.show_card(data, "How well does it train?", "It trains to a plateau.", budget="10 iterations")
    (data / "summary.json").write_text(json.dumps({"schedule": {"training_seconds": 600.0}}))
    index = {"dataset": "demo", "notebooks": {
        "02_sampler": {"status": "ok", "wall_s": 42.0, "html": "02_sampler.html", "data_dir": "02_sampler_data/",
                       "parameters": {"iterations": 10}},
        "03_evaluation": {"status": "ok", "wall_s": 7.0, "html": "03_evaluation.html",
                          "data_dir": "03_evaluation_data/", "parameters": {}}}}
    page = reports.render_index(index, (), tmp_path, "The headline: **L2P 0.4**", [("README", "../../README.md")])
    assert page.index("The headline") < page.index("Reports") < page.index("Run status")
    assert "<strong>L2P 0.4</strong>" in page
    assert "It trains to a plateau." in page and "03 · How good is it?" in page  # a card, or the report's title
    assert "10 min" in page and "42 s" in page  # training and execution, apart
    assert 'href="../../README.md"' in page


def test_the_screenshot_script_names_what_is_missing(tmp_path, monkeypatch, capsys):
    from motion_transition.study import screenshots

    monkeypatch.setattr(screenshots.shutil, "which", lambda name: None)
    assert screenshots.main([str(tmp_path), "--out", str(tmp_path / "shots")]) == 1
    assert "install the Debian package chromium" in capsys.readouterr().out


def test_the_evaluation_card_computes_its_ratios_and_targets_by_hand():
    at = {"5": 1.0, "15": 2.0, "30": 4.0, "45": 5.0}
    results = {"interp": {"L2P": at, "arrival_cm": at},
               "model": {"L2P": {"5": 0.5, "15": 0.8, "30": 1.6, "45": 3.0}, "arrival_cm": {"5": 1, "15": 2, "30": 3, "45": 4},
                         "foot_skate": {"5": 0.3, "15": 0.2, "30": 0.4, "45": 0.4}},
               "ground_truth": {"foot_skate": {"5": 0.2, "15": 0.2, "30": 0.2, "45": 0.2}}}
    trained = {"iterations": 100, "batch_size": 8, "fraction_of_paper": 100 / 300000, "paper_iterations": 300000,
               "training_hours": 0.5, "dataset": "demo"}
    entry = cards.evaluation_card(results, trained)
    assert "0.50 / 0.40 / 0.40 of Interpolation's" in entry["answer"]      # 0.5/1, 0.8/2, 1.6/4
    assert "1.5 / 1.0 / 2.0×" in entry["answer"]                           # 0.3/0.2, 0.2/0.2, 0.4/0.2
    states = {target: state for target, state, _ in entry["targets"]}
    assert list(states.values()) == ["met", "missed", "missed"]           # 0.40 <= 0.40; 3 cm > 2.5; 2.0x > 1.5x


def _figure_png() -> bytes:
    import io

    import matplotlib
    matplotlib.use("Agg")
    from matplotlib.figure import Figure

    fig = Figure(figsize=(4, 2.5), dpi=100)
    ax = fig.subplots()
    for k in range(5):
        ax.plot(range(50), [((i * (k + 1)) % 17) / 17 for i in range(50)], label=f"line {k}")
    ax.legend()
    buffer = io.BytesIO()
    fig.savefig(buffer, format="png")
    return buffer.getvalue()


def test_embedded_figures_and_animation_frames_are_stored_smaller_and_look_the_same():
    import base64
    import io

    import numpy as np
    from PIL import Image

    png = _figure_png()
    encoded = base64.b64encode(png).decode("ascii")
    # An animation player (matplotlib's to_jshtml) breaks a frame's base64 with backslash-newline.
    framed = "\\\n".join(encoded[k:k + 76] for k in range(0, len(encoded), 76))
    page = (f'<img src="data:image/png;base64,{encoded}"><script>frames[0] = "data:image/png;base64,{framed}";'
            f'</script><img src="data:image/png;base64,bm90IGFuIGltYWdl">')
    out = reports.compress_images(page)
    assert len(out) < 0.8 * len(page)
    assert "bm90IGFuIGltYWdl" in out            # base64 that is no picture is left as it was
    found = re.findall(r"data:image/png;base64,([A-Za-z0-9+/=]+)", out)
    original = np.asarray(Image.open(io.BytesIO(png)).convert("RGBA"), float)
    for shrunk in found[:2]:
        image = np.asarray(Image.open(io.BytesIO(base64.b64decode(shrunk))).convert("RGBA"), float)
        assert image.shape == original.shape
        assert np.abs(image - original).mean() < 2.0   # of 255: the same picture to the eye


def test_the_manifold_card_states_its_figures_and_budget_as_computed_by_hand():
    summary = {"dataset": "bandai-namco-2", "model": {"latent_size": 32}, "hardware": {"processor": "Test CPU"},
               "iterations": {"steps_done": 3000, "batch_size": 256, "percent_of_paper_50000": 6.0,
                              "elapsed_seconds": 2400.0},
               "evaluation": {"horizons": [1, 25], "kl_total": 9.84, "active_dimensions": list(range(14)),
                              "position_error_cm": {"posterior": {"first": 0.18, "last": 3.5},
                                                    "prior": {"first": 0.3, "last": 6.0},
                                                    "constant_velocity": {"first": 0.5, "last": 48.2}},
                              "foot_skate_cm_per_frame": {"posterior": 0.36, "prior": 0.37, "ground_truth": 0.20}}}
    card = cards.manifold_card(summary)
    assert "within 3.5 cm" in card["answer"] and "drifts 48 cm" in card["answer"]
    assert "1.8× the ground truth's" in card["answer"]        # 0.36 / 0.20
    assert "14 of 32 latent dimensions" in card["answer"]
    assert card["budget"] == "3,000 iterations of batch 256 (6.0 % of the paper's 50,000), 40 min of training on " \
                             "Test CPU (bandai-namco-2)."


def test_the_data_card_states_the_split_and_the_baselines_as_written():
    summary = {"dataset": "d", "clips": 2902, "joints": 21, "contents": list("abcdefghij"), "styles": list("abcdefg"),
               "train_clips": 2640, "test_clips": 262, "duration_min": {"train": 194.9, "test": 18.9, "total": 213.9},
               "benchmark_test_windows": 542, "windows_65_at_40": {"train": 5703, "test": 542}}
    lengths = ("5", "15", "30", "45")
    baselines = {"interp": {"L2P": dict(zip(lengths, (1.01, 2.43, 3.13, 3.56)))},
                 "zerovel": {"L2P": dict(zip(lengths, (2.27, 3.90, 5.52, 7.46)))},
                 "ground_truth": {"foot_skate": dict(zip(lengths, (0.19, 0.21, 0.21, 0.20)))}}
    card = cards.data_card(summary, baselines)
    assert card["answer"] == ("2,902 clips, 214 min of motion (21 joints) in 10 contents × 7 styles; 2,640 clips train, "
                              "262 test. On the 542 test windows Interpolation reaches L2P 1.01 / 2.43 / 3.13 at "
                              "5 / 15 / 30 frames.")
    assert ("L2P of standing still (zero velocity)", "2.27 / 3.90 / 5.52") in card["figures"]
