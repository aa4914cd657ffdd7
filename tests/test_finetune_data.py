"""The data-against-quality measurement's parts: which clips a point is given, the folder of BVH
files it is written as, and the rows and page gathered from finished points."""

from __future__ import annotations

import json
import zipfile

import pytest

from motion_transition.study import finetune_data as fd

CLIPS = ([{"name": f"run_{i:03d}.bvh", "content": "run", "split": "train"} for i in range(6)]
         + [{"name": f"turn_{i:03d}.bvh", "content": "turn", "split": "train"} for i in range(3)]
         + [{"name": f"wave_{i:03d}.bvh", "content": "wave", "split": "train"} for i in range(2)]
         + [{"name": "run_010.bvh", "content": "run", "split": "test"},
            {"name": "walk_000.bvh", "content": "walk", "split": "train"}])
CLASSES = ("run", "turn", "wave")


def test_points_name_their_clips_and_seed_and_refuse_anything_else():
    assert fd.Point.parse("clips=5-s2") == fd.Point(5, 2) and fd.Point.parse("clips=all-s0").clips is None
    assert fd.Point(20, 1).name == "clips=20-s1"
    for bad in ("clips=5", "5-s0", "clips=-1-s0"):
        with pytest.raises(ValueError, match="clips=K-sS"):
            fd.Point.parse(bad)
    with pytest.raises(ValueError, match="released held-out pair"):
        fd.Point.parse("clips=0-s0")


def test_clips_are_taken_in_turn_from_each_class_by_seed():
    five = fd.choose_clips(CLIPS, CLASSES, 5, seed=0)
    by_class = [sum(name.startswith(c) for name in five) for c in CLASSES]
    assert by_class == [2, 2, 1] and len(set(five)) == 5
    assert fd.choose_clips(CLIPS, CLASSES, 5, seed=0) == five  # the seed decides
    assert any(fd.choose_clips(CLIPS, CLASSES, 5, seed=s) != five for s in range(1, 6))
    everything = fd.choose_clips(CLIPS, CLASSES, None, seed=3)
    assert len(everything) == 11 and "run_010.bvh" not in everything and "walk_000.bvh" not in everything
    assert fd.choose_clips(CLIPS, CLASSES, 9, seed=1)[:0] == [] and \
        sum(n.startswith("wave") for n in fd.choose_clips(CLIPS, CLASSES, 9, seed=1)) == 2  # a class runs out
    assert fd.test_clips(CLIPS, CLASSES) == ["run_010.bvh"]
    with pytest.raises(ValueError, match="12 clips asked for, but the classes have 11"):
        fd.choose_clips(CLIPS, CLASSES, 12, seed=0)


def test_a_point_s_folder_holds_its_files_under_train_and_test(tmp_path):
    archive = tmp_path / "data.zip"
    with zipfile.ZipFile(archive, "w") as z:
        for clip in CLIPS:
            z.writestr(f"data/{clip['name']}", f"HIERARCHY {clip['name']}\n")
            z.writestr(f"data/{clip['name'][:-4]}.json", "{}")
    folder = fd.write_folder(archive, tmp_path / "point" / "motion", ["run_001.bvh", "wave_000.bvh"], ["run_010.bvh"])
    assert sorted(p.relative_to(folder).as_posix() for p in folder.rglob("*.bvh")) == [
        "test/run_010.bvh", "train/run_001.bvh", "train/wave_000.bvh"]
    assert (folder / "train" / "run_001.bvh").read_text() == "HIERARCHY run_001.bvh\n"
    assert json.loads((folder / "clips.json").read_text())["train"] == ["run_001.bvh", "wave_000.bvh"]
    fd.write_folder(archive, folder, ["run_002.bvh"], ["run_010.bvh"])  # another list replaces it whole
    assert sorted(p.name for p in (folder / "train").iterdir()) == ["run_002.bvh"]
    with pytest.raises(ValueError, match="no BVH file 'nope.bvh'"):
        fd.write_folder(archive, tmp_path / "other", ["nope.bvh"], [])
    assert not (tmp_path / "other").exists()


def _finished(folder, l2p30, skate15, minutes=(10.0, 12.0), train=None):
    data = folder / "reports" / "bvh" / "03_evaluation_data"
    data.mkdir(parents=True)
    figures = {"L2P": {"5": 1.0, "15": 2.0, "30": l2p30}, "foot_skate": {"5": 0.2, "15": skate15, "30": 0.3},
               "arrival_cm": {"5": 1.0, "15": 2.0, "30": 3.0}}
    (data / "benchmark.json").write_text(json.dumps({
        "model": figures, "interp": {**figures, "L2P": {"5": 2.0, "15": 4.0, "30": 6.0}},
        "ground_truth": {"foot_skate": {"15": 0.25}}, "n_windows": 42}))
    (data / "summary.json").write_text(json.dumps({"trained": {"iterations": 400}}))
    for notebook, record in (("01_manifold", {"iterations": {"elapsed_seconds": minutes[0] * 60, "steps_done": 900}}),
                             ("02_sampler", {"schedule": {"training_seconds": minutes[1] * 60, "iterations_done": 400}})):
        (folder / "trained" / "bvh" / f"{notebook}_data").mkdir(parents=True)
        (folder / "trained" / "bvh" / f"{notebook}_data" / "summary.json").write_text(json.dumps(record))
    if train is not None:
        (folder / "motion").mkdir()
        (folder / "motion" / "clips.json").write_text(json.dumps({"train": train, "test": []}))


def test_finished_points_gather_into_rows_and_a_page(tmp_path):
    root = tmp_path / "build"
    _finished(root / "released-held-out-pair-0-clips", 5.0, 0.9)
    _finished(root / "released-standard-pair-trained-on-all-of-them", 3.0, 0.5)
    _finished(root / "clips=5-s0", 4.4, 0.7)
    _finished(root / "clips=5-s1", 4.6, 0.8)
    _finished(root / "clips=all-s0", 3.5, 0.6, train=[f"c{i}.bvh" for i in range(30)])
    table = fd.gather(root, ["clips=5-s0", "clips=5-s1", "clips=20-s0", "clips=all-s0"]).set_index("point")
    assert list(table.index) == ["released held-out pair (0 clips)", "released standard pair (trained on all of them)",
                                 "clips=5-s0", "clips=5-s1", "clips=all-s0"]  # clips=20-s0 has not finished
    assert table.loc["clips=all-s0", "clips"] == 30
    assert table.loc["clips=5-s1", "L2P@30"] == 4.6 and table.loc["clips=5-s1", "Interpolation L2P@30"] == 6.0
    assert table.loc["clips=5-s0", "manifold minutes"] == 10.0 and table.loc["clips=5-s0", "sampler iterations"] == 400
    page = fd.write_report(table.reset_index(), tmp_path / "report").read_text()
    card = json.loads((tmp_path / "report" / "card.json").read_text())
    assert card["answer"] == ("L2P at 30 frames: 5.00 with no clip of the unseen classes, 4.50 after 5 clips, "
                              "3.50 after 30 clips; the pair trained on all of them from the start: 3.00.")
    assert "data:image/png;base64," in page and "http" not in page.split("<body", 1)[1]


def test_points_finished_on_another_machine_come_from_the_committed_table(tmp_path):
    """A point whose folder is gone (a new machine's empty build/) keeps the row its report
    committed; a point finished here again replaces that row; unwanted rows are dropped."""
    first = tmp_path / "first-machine"
    _finished(first / "released-held-out-pair-0-clips", 5.0, 0.9)
    _finished(first / "clips=5-s0", 4.4, 0.7)
    fd.write_report(fd.gather(first, ["clips=5-s0"]), tmp_path / "report")
    committed = tmp_path / "report" / "points.csv"

    second = tmp_path / "second-machine"
    _finished(second / "clips=5-s1", 4.6, 0.8)
    _finished(second / "released-held-out-pair-0-clips", 5.2, 0.9)  # scored again here: this one counts
    table = fd.gather(second, ["clips=5-s0", "clips=5-s1"], committed).set_index("point")
    assert list(table.index) == ["released held-out pair (0 clips)", "clips=5-s0", "clips=5-s1"]
    assert table.loc["clips=5-s0", "L2P@30"] == 4.4 and table.loc["clips=5-s0", "manifold minutes"] == 10.0
    assert table.loc["released held-out pair (0 clips)", "L2P@30"] == 5.2
    assert list(fd.gather(second, ["clips=5-s1"], committed)["point"]) == ["released held-out pair (0 clips)",
                                                                           "clips=5-s1"]
