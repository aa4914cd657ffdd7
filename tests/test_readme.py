"""The README and the detailed results say what the committed reports and benchmark JSON files say.

The README's headline and set-up sentence are generated (``study/front_door.py``) and compared
whole; outside them its prose holds no result at all. Each table of ``docs/results.md`` is read
from its markdown and every cell compared with the file it names as its source, at the
precision the table prints. A re-run report that is not carried into them (or a number typed by
hand) fails here.
"""

from __future__ import annotations

import json
import re
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
README = (ROOT / "README.md").read_text(encoding="utf-8")
RESULTS = (ROOT / "docs" / "results.md").read_text(encoding="utf-8")


def markdown_table(header_start: str) -> list[dict[str, str]]:
    """The rows of the results document's table whose header line starts with ``header_start``,
    as ``{column: cell}`` with bold markers stripped."""
    lines = RESULTS.splitlines()
    starts = [i for i, line in enumerate(lines) if line.startswith(header_start)]
    assert len(starts) == 1, f"expected one table starting {header_start!r} in docs/results.md, found {len(starts)}"
    header = [cell.strip() for cell in lines[starts[0]].strip("|").split("|")]
    rows = []
    for line in lines[starts[0] + 2:]:
        if not line.startswith("|"):
            break
        cells = [cell.strip().replace("**", "") for cell in line.strip().strip("|").split("|")]
        rows.append(dict(zip(header, cells)))
    return rows


def _per_length(cell: str) -> list[str]:
    return [part.strip() for part in cell.split("/")]


BENCHMARK_JSON = ROOT / "reports" / "bandai-namco-2" / "03_evaluation_data" / "benchmark.json"
METHOD_ROWS = {"Zero-Velocity": "zerovel", "Interpolation": "interp", "the sampler (ours)": "model"}
# README column -> (metric key, printed decimals)
BENCHMARK_COLUMNS = {"L2Q 5/15/30/45": ("L2Q", 2), "L2P 5/15/30/45": ("L2P", 2),
                     "NPSS 5/15/30/45": ("NPSS", 4), "foot skate (cm/frame) 5/15/30/45": ("foot_skate", 3),
                     "arrival (cm) 5/15/30/45": ("arrival_cm", 2)}
LENGTHS = ("5", "15", "30", "45")


def test_the_benchmark_table_is_the_committed_evaluation():
    results = json.loads(BENCHMARK_JSON.read_text())
    rows = markdown_table("| method | L2Q")
    assert {row["method"] for row in rows} >= set(METHOD_ROWS) | {"ground truth"}
    for row in rows:
        for column, (metric, decimals) in BENCHMARK_COLUMNS.items():
            if row["method"] == "ground truth":
                source = results["ground_truth"].get(metric)
                if source is None:
                    assert set(_per_length(row[column])) == {"–"}, (row["method"], column)
                    continue
            else:
                source = results[METHOD_ROWS[row["method"]]][metric]
            expected = [f"{source[n]:.{decimals}f}" for n in LENGTHS]
            assert _per_length(row[column]) == expected, (row["method"], column)


def test_the_benchmark_table_counts_the_committed_windows():
    n_windows = json.loads(BENCHMARK_JSON.read_text())["n_windows"]
    assert f"Benchmark on the {n_windows} test windows" in RESULTS


def _number(cell: str) -> float:
    return float(cell.replace(",", "").rstrip("×"))


@pytest.mark.parametrize("model", ["manifold", "sampler"])
def test_the_training_speed_table_is_the_committed_benchmark(model):
    bench = json.loads((ROOT / "reports" / "bench_train.json").read_text())[model]
    rows = [row for row in markdown_table("| model | configuration | batch") if row["model"] == model]
    assert {row["configuration"] for row in rows} == set(bench["configs"]), model
    for row in rows:
        config = bench["configs"][row["configuration"]]
        assert int(row["batch"]) == config["batch_size"] and int(row["threads"]) == config["threads"], row
        assert row["precision"] == config["precision_used"], row
        assert _number(row["sample-frames/s"]) == round(config["sample_frames_per_second"]), row
        ratio = config["sample_frames_per_second"] / bench["reference"]
        assert row["× reference"] == f"{ratio:.2f}×", row


def test_the_inference_table_is_the_committed_benchmark():
    """Each path's median (p99) in the results document is the committed benchmark's, read from
    the JSON itself, one column per released pair; and the block is what the front door writes."""
    from motion_transition.study.inference_table import inference_block

    files = {"real-time default, LSTM 512": ROOT / "reports" / "bandai-namco-2-realtime" / "bench_inference.json",
             "paper-size, LSTM 1024": ROOT / "reports" / "bandai-namco-2" / "bench_inference.json"}
    benches = {label: json.loads(path.read_text()) for label, path in files.items()}
    names = {"eager PyTorch": "eager", "`eager`": "fast", "`trace`": "trace", "`onnx`": "onnx",
             "`compact-onnx`": "compact-onnx", "`compact-int8`": "compact-int8", "`compact-int8-all`": "compact-int8-all"}
    rows = markdown_table("| path (`FastGenerator")
    assert len(rows) == len(names)
    for row in rows:
        path = row["path (`FastGenerator(backend=...)`)"]
        key = next(key for prefix, key in names.items() if path.startswith(prefix + " ") or path == prefix)
        for label, bench in benches.items():
            entry = bench["latency_batch1_1thread"][key]
            median, p99 = re.fullmatch(r"([\d.]+) \(([\d.]+)\)", row[f"{label}: ms a frame"]).groups()
            assert (median, p99) == (f"{entry['ms_per_frame_median']:.2f}", f"{entry['ms_per_frame_p99']:.2f}"), path
    block = RESULTS.split("<!-- inference -->", 1)[1].split("<!-- /inference -->", 1)[0]
    assert block == "\n" + inference_block(reports_dir=ROOT / "reports")


def test_the_claims_are_the_committed_effects():
    """The results document's list of what the ablations claim is what the committed effects files say."""
    from motion_transition.study.sweep_claims import readme_claims

    block = RESULTS.split("<!-- claims -->\n", 1)[1].split("<!-- /claims -->", 1)[0]
    assert block == readme_claims("bandai-namco-2", ROOT / "reports")


def _block(text: str, name: str) -> str:
    return text.split(f"<!-- {name} -->", 1)[1].split(f"<!-- /{name} -->", 1)[0]


def test_the_headline_is_generated_from_the_committed_reports():
    from motion_transition.study.front_door import headline, setup_sentence

    assert _block(README, "headline").lstrip("\n") == headline("bandai-namco-2", ROOT / "reports")
    assert _block(README, "setup") == setup_sentence(ROOT / "reports").strip()


# Numbers the README may carry outside its generated blocks and its code: the paper's citation,
# the data set's, the Python version, the licences' versions and the glossary's frame rate.
# Nothing measured. (A digit inside a name, as in LaFAN1 or SHA-256, is not a number.)
README_CONSTANTS = {"41", "4", "2022", "2205.02540", "2306.08861", "2023", "3.11", "4.0", "30"}


def test_the_readme_prose_states_no_figure_outside_its_generated_blocks():
    text = README
    for name in ("headline", "setup"):
        text = text.replace(_block(text, name), "")
    text = re.sub(r"```.*?```", "", text, flags=re.S)   # command lines
    text = re.sub(r"`[^`]*`", "", text)                # code spans: paths, options
    text = re.sub(r"\]\([^)]*\)|<https?://[^>]*>", "", text)  # link targets
    numbers = set(re.findall(r"(?<![\w-])\d+(?:[.,]\d+)*(?!\w)", text))
    assert numbers <= README_CONSTANTS, sorted(numbers - README_CONSTANTS)


def test_the_readme_is_a_front_door():
    assert len(README.encode()) < 14_000  # a fifth of the lab notebook it was


def test_every_number_of_the_cited_passages_is_in_the_files_they_cite():
    from motion_transition.study.number_check import blocks, unmatched

    assert len(blocks(RESULTS)) >= 3
    assert unmatched(RESULTS, ROOT) == []


def test_the_pairs_table_is_what_03_scored_for_each_pair():
    """The side-by-side table's cells, recomputed here from 03's files: the benchmark's L2P, and
    the standing windows' foot skate over their own ground truth (one group, so no weighting)."""
    import pandas as pd

    from motion_transition.study.pairs_table import pairs_block

    rows = markdown_table("| figure (at 5 / 15 / 30 / 45 frames")
    folders = {"paper-size (LSTM 1024)": ROOT / "reports" / "bandai-namco-2"}
    if (ROOT / "reports" / "bandai-namco-2-realtime" / "03_evaluation_data").is_dir():
        folders["real-time default (LSTM 512)"] = ROOT / "reports" / "bandai-namco-2-realtime"
    by_name = {row[next(iter(row))]: row for row in rows}
    for label, folder in folders.items():
        bench = json.loads((folder / "03_evaluation_data" / "benchmark.json").read_text())
        assert by_name["L2P"][label] == " / ".join(f"{bench['model']['L2P'][n]:.3f}" for n in ("5", "15", "30", "45"))
        content = pd.read_csv(folder / "03_evaluation_data" / "per_content.csv")
        standing = content[(content["group"] == "hand motions") & (content["metric"] == "foot_skate")]
        at = standing.set_index(["method", "length"])["value"]
        expected = " / ".join(f"{at[('model', n)] / at[('ground_truth', n)]:.1f}" for n in (5, 15, 30))
        name = next(name for name in by_name if name.startswith("foot skate ÷ ground truth's, standing")
                    and not name.endswith("clean-up"))
        assert by_name[name][label] == expected
    block = RESULTS.split("<!-- pairs -->", 1)[1].split("<!-- /pairs -->", 1)[0]
    assert block == "\n" + pairs_block(reports_dir=ROOT / "reports")


def test_the_real_time_pairs_index_states_the_latency_as_the_readme_does():
    """The real-time pair's own report index names its step as the default's, not the paper-size one."""
    from motion_transition.study.front_door import latency_sentence

    here = latency_sentence(ROOT / "reports" / "bandai-namco-2-realtime")
    assert here == latency_sentence(ROOT / "reports" / "bandai-namco-2") and "real-time default" in here
