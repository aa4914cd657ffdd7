"""The README's headline, written from committed files alone: the released pair's benchmark
beside Interpolation and the paper, foot skate by content, the paper's claims as notebook 08
judged them, what the ablations found, and the real-time step's latency with its host.

A test keeps the README's block between ``<!-- headline -->`` and ``<!-- /headline -->`` equal
to :func:`headline`, so that no figure on the front page is typed by hand and a re-rendered
report that is not carried to it fails."""

from __future__ import annotations

import json
from pathlib import Path

import pandas as pd

from motion_transition.evaluation.latency import bench_records
from motion_transition.study.cards import slash_join as _join
from motion_transition.study.pairs_table import LENGTHS, LOCOMOTION, STANDING, content_ratios

# The real-time default's reports sit beside the reproduction's: reports/<dataset>-realtime/.
REALTIME_SUFFIX = "-realtime"


def _read_json(path: Path) -> dict:
    return json.loads(path.read_text(encoding="utf-8"))


def benchmark_table(root: Path) -> str:
    """Markdown: Interpolation, the released sampler and the paper's method on LaFAN1, as L2P,
    L2P over Interpolation's, foot skate over the ground truth's and arrival."""
    from motion_transition.study.paper_figures import PAPER_TABLE1

    bench = _read_json(root / "03_evaluation_data" / "benchmark.json")
    interp, model, truth = bench["interp"], bench["model"], bench["ground_truth"]["foot_skate"]
    def row(name, scores):
        return (f"| {name} | {_join([scores['L2P'][n] for n in LENGTHS], '.2f')} | "
                f"{_join([scores['L2P'][n] / interp['L2P'][n] for n in LENGTHS], '.2f')} | "
                f"{_join([scores['foot_skate'][n] / truth[n] for n in LENGTHS], '.1f')} | "
                f"{_join([scores['arrival_cm'][n] for n in LENGTHS], '.1f')} |")
    paper = PAPER_TABLE1["paper"]
    paper_row = (f"| the paper's method, on LaFAN1 (its Table 1) | {_join(list(paper['L2P']) + [None], '.2f')} | "
                 f"{_join([m / i for m, i in zip(paper['L2P'], PAPER_TABLE1['interp']['L2P'])] + [None], '.2f')} | "
                 f"{_join([m / g for m, g in zip(paper['foot_skate'], PAPER_TABLE1['ground_truth']['foot_skate'])] + [None], '.1f')} | – |")
    return "\n".join([
        "| at 5 / 15 / 30 / 45 frames | L2P | L2P ÷ Interpolation's | foot skate ÷ ground truth's | arrival (cm) |",
        "|---|---|---|---|---|",
        row("Interpolation", interp),
        row("**the sampler**", model),
        paper_row,
    ])


def _per_content(root: Path) -> pd.DataFrame:
    table = pd.read_csv(root / "03_evaluation_data" / "per_content.csv")
    return table[table["metric"] == "foot_skate"]


def content_sentence(root: Path) -> str:
    """Foot skate over each group's own ground truth, standing against locomotion."""
    table = _per_content(root)
    standing, n_standing = content_ratios(table, [STANDING], "model")
    moving, n_moving = content_ratios(table, [g for g in LOCOMOTION if g in set(table["group"])], "model")
    lengths = " / ".join(str(int(n)) for n in sorted(table["length"].unique()))
    sentence = (f"By content (each group over its own ground truth, at {lengths} frames): in locomotion "
                f"({n_moving} windows) the sampler's feet skate {_join(moving, '.1f')}× the ground truth's; while the "
                f"character stands and gestures ({n_standing} windows, where planted feet should not move) "
                f"{_join(standing, '.0f')}×, the first artifact a game engineer would see.")
    if "model + clean-up" in set(table["method"]):
        cleaned, _ = content_ratios(table, [STANDING], "model + clean-up")
        sentence += (f" The run-time clean-up (`--foot-lock`: planted feet held by two-bone IK, the last frames "
                     f"eased onto the target) brings the standing feet to {_join(cleaned, '.1f')}× (notebook 03).")
    return sentence


def budget_sentence(root: Path) -> str:
    manifold = _read_json(root / "01_manifold_data" / "summary.json")["iterations"]
    sampler = _read_json(root / "02_sampler_data" / "summary.json")["schedule"]
    hardware = sampler["hardware"]
    return (f"Trained on {sampler.get('dataset') or root.name} on {hardware['cpu_count']} CPU cores ({hardware['processor']}): the manifold "
            f"{manifold['steps_done']:,} iterations at batch {manifold['batch_size']} "
            f"({manifold['elapsed_seconds'] / 60:.0f} min, {manifold['percent_of_paper_50000']:.1f} % of the paper's "
            f"stage-1 horizon), the sampler {sampler['iterations_done']:,} iterations at batch "
            f"{sampler['batch_size']} ({sampler['training_seconds'] / 60:.0f} min, "
            f"{100 * sampler['fraction_of_paper']:.2f} % of the paper's {sampler['paper_iterations']:,}); "
            f"scored on the {_read_json(root / '03_evaluation_data' / 'benchmark.json')['n_windows']} test windows. "
            f"The data sets differ (the paper's is LaFAN1), so compare the ratios.")


def claims_list(root: Path) -> str:
    """The paper's claims as notebook 08 judged them, one line each."""
    path = root / "08_paper_tables_data" / "verdicts.csv"
    verdicts = pd.read_csv(path, keep_default_na=False)
    lines = []
    for _, row in verdicts.iterrows():
        n_a, _, n_b = row["seeds"].partition(" vs ")
        seeds = f"{n_a} against {n_b} seed" + ("" if n_b.strip() == "1" else "s")
        figures = f"; here {row['this study']}; the paper: {row['paper (LaFAN1)']}" if row["this study"] else ""
        lines.append(f"- {row['claim']}: **{row['verdict']}** ({seeds}{figures})")
    return "\n".join(lines)


def ablation_sentence(root: Path) -> str:
    """How many comparisons of the sweeps are findings and leads, and the rule's measured rate."""
    from motion_transition.study.effect_rule import FINDING, LEAD, strongest
    from motion_transition.study.effects_files import ABLATION_SWEEPS, EFFECT_SOURCES

    found, leads = [], 0
    for sweep, folder, files in EFFECT_SOURCES:
        if sweep not in ABLATION_SWEEPS:
            continue
        path = root / folder / files[0]
        if not path.is_file():
            continue
        judged = pd.read_csv(path, keep_default_na=False, na_values=[""])
        for group, rows in judged.groupby("group", sort=False):
            strength = strongest(rows)
            if strength == FINDING:
                found.append(f"`{sweep}` {group}")
            elif strength == LEAD:
                leads += 1
    # the rates of the families this sentence counts findings of (09's, a few runs so far, apart)
    rates = {sweep: entry for sweep, entry in _read_json(root / "ablations" / "effect_rule.json").get("overall", {}).items()
             if sweep in ABLATION_SWEEPS}
    rate = ""
    if rates:
        # The family with the most flags (then the fewest comparisons) states the rule's rate.
        worst = max(rates.values(), key=lambda e: (e["per_comparison"]["flagged"], -e["per_comparison"]["of"]))
        measured = worst["per_comparison"]
        flagged = (f"none of the {measured['of']} of any family" if measured["flagged"] == 0 else
                   f"at most {measured['flagged']} of {measured['of']} in a family")
        rate = (f"; on null comparisons (a seed against its configuration's other seeds) the rule flagged "
                f"{flagged} (95 % interval up to {100 * measured['ci95'][1]:.0f} %)")
    return (f"The ablations (the study's own; the paper has none): {len(found)} findings on several seeds a side "
            f"({', '.join(found)}), {leads} leads{rate}.")


def _step_figures(bench: dict) -> str:
    """One benchmark file's compact int8 step: its median, and its p99 with the load when it started."""
    step = bench_records(bench)["compact-int8"]
    load = step.load_average_before
    load_text = f", load average {load:.1f} when it started" if load is not None else ""
    return f"{step.ms_per_frame_median:.2f} ms a frame (median; p99 {step.ms_per_frame_p99:.2f} ms{load_text})"


def _step_conditions(bench: dict) -> str:
    step = bench_records(bench)["compact-int8"]
    return (f"batch {step.batch}, {'one thread' if step.threads == 1 else f'{step.threads} threads'}, "
            f"{step.frames:,} frames, on a {bench['machine']['cpu_count']}-core {step.cpu_model}"
            + (f" with {bench['machine']['cache']}" if bench["machine"].get("cache") else "") + ")")


def _goal(bench: dict) -> str:
    """Whether the step meets the 1 ms goal, and what bounds it where it does not."""
    from motion_transition.study.inference_table import GOAL_MEDIAN_MS

    step = bench_records(bench)["compact-int8"]
    if step.ms_per_frame_median <= GOAL_MEDIAN_MS:
        return f"within the {GOAL_MEDIAN_MS:g} ms goal"
    floor = (f": the {step.weight_bytes / 1e6:.1f} MB of weights it reads a frame take {step.read_floor_ms:.2f} ms "
             f"at this core's read rate" if step.read_floor_ms is not None else "")
    return f"above the {GOAL_MEDIAN_MS:g} ms goal{floor}"


def latency_sentence(root: Path) -> str:
    """The real-time step's latency as the committed inference benchmarks recorded it, read
    through :func:`~motion_transition.evaluation.latency.bench_records` (a file of any age): the
    real-time default's (``<root>-realtime/bench_inference.json``) where it is released, and the
    paper-size sampler's."""
    if root.name.endswith(REALTIME_SUFFIX):  # the real-time pair's own index: its folder is the default's
        root = root.parent / root.name[: -len(REALTIME_SUFFIX)]
    paper = _read_json(root / "bench_inference.json")
    default = root.parent / f"{root.name}{REALTIME_SUFFIX}" / "bench_inference.json"
    if not default.is_file():
        return (f"Real time (`benchmarks/bench_inference.py`, {_step_conditions(paper)}: the compact int8 step of "
                f"the paper-size sampler takes {_step_figures(paper)}, {_goal(paper)}.")
    default = _read_json(default)
    return (f"Real time (`benchmarks/bench_inference.py`, {_step_conditions(default)}: the compact int8 step of "
            f"the real-time default (LSTM 512, the generator's default) takes {_step_figures(default)}, "
            f"{_goal(default)}; the paper-size sampler's {_step_figures(paper)}, {_goal(paper)}. Every path and "
            f"goal: `docs/results.md`, \"Inference speed\".")


def setup_sentence(reports_dir="reports") -> str:
    """How long the README's two commands took from a fresh clone, as
    ``benchmarks/bench_fresh_clone.py`` recorded it (``reports/fresh_clone.json``)."""
    path = Path(reports_dir) / "fresh_clone.json"
    if not path.is_file():
        return "Not yet timed from a fresh clone (`benchmarks/bench_fresh_clone.py` records it).\n"
    record = _read_json(path)
    study, test = record["commands"].get("study"), record["commands"].get("test")
    def minutes(entry):
        return f"{entry['seconds'] / 60:.0f} min"
    counts = test["counts"] if test else {}
    tally = ", ".join(f"{n} {word}" for word, n in counts.items())
    note = f" ({record['note']})" if record.get("note") else ""
    if not record["ok"]:
        failed = next(name for name, entry in record["commands"].items() if entry["returncode"] != 0)
        return (f"From a fresh clone of `{record['commit']}` on {record['date']}, `make {failed}` failed "
                f"(`benchmarks/bench_fresh_clone.py`, `reports/fresh_clone.json`).\n")
    return (f"Timed from a fresh clone of `{record['commit']}` on {record['date']} on a {record['cpu_count']}-core "
            f"{record['processor']}{note}: `make study` {minutes(study)} including the set-up, then `make test` "
            f"{minutes(test)} ({tally}) (`benchmarks/bench_fresh_clone.py`, `reports/fresh_clone.json`).\n")


def claims_section(root: Path) -> str:
    """The paper's claims with the budget their runs trained on (notebook 08's card says it)."""
    card = root / "08_paper_tables_data" / "card.json"
    budget = _read_json(card)["budget"] if card.is_file() else ""
    return (f"The paper's claims, retrained here side by side at one budget (notebook 08; the method's row is the "
            f"sweeps' paper setting). {budget}\n\n" + claims_list(root))


SECTIONS = (budget_sentence, benchmark_table, content_sentence, claims_section, ablation_sentence, latency_sentence)


def headline(dataset: str = "bandai-namco-2", reports_dir="reports", strict: bool = True) -> str:
    """The README's headline block; with ``strict=False`` (a data set's report index, which may
    lack some of the files: the tiny study has no inference benchmark) each section whose files
    are missing is left out, and "" is returned when none can be written."""
    root = Path(reports_dir) / dataset
    parts = []
    for section in SECTIONS:
        try:
            parts.append(section(root))
        except (OSError, KeyError, ValueError, IndexError):
            if strict:
                raise
    return "\n\n".join(parts).strip() + "\n" if parts else ""


def rewrite_blocks(path: Path, blocks: dict[str, str]) -> Path:
    """Replace each ``<!-- name -->...<!-- /name -->`` block of the file ``path`` with its text."""
    from motion_transition.util import atomic

    text = path.read_text(encoding="utf-8")
    for name, body in blocks.items():
        start, end = f"<!-- {name} -->", f"<!-- /{name} -->"
        if start not in text or end not in text:
            raise ValueError(f"{path}: no {start} ... {end} block to regenerate")
        before, rest = text.split(start, 1)
        text = before + start + body + end + rest.split(end, 1)[1]
    atomic.write_text(path, text)
    return path


def rewrite_readme(readme="README.md", dataset: str = "bandai-namco-2", reports_dir="reports") -> Path:
    """Regenerate the README's ``headline`` and ``setup`` blocks in place (after a re-render)."""
    return rewrite_blocks(Path(readme), {"headline": "\n" + headline(dataset, reports_dir),
                                          "setup": setup_sentence(reports_dir).strip()})


def rewrite_results(results="docs/results.md", dataset: str = "bandai-namco-2", reports_dir="reports") -> Path:
    """Regenerate the results document's ``inference`` and ``pairs`` blocks from the committed reports
    (its ``claims`` block: :mod:`~motion_transition.study.refresh`)."""
    from motion_transition.study.inference_table import inference_block
    from motion_transition.study.pairs_table import pairs_block

    return rewrite_blocks(Path(results), {"inference": "\n" + inference_block(dataset, reports_dir),
                                          "pairs": "\n" + pairs_block(dataset, reports_dir)})


if __name__ == "__main__":
    print(f"rewrote {rewrite_readme()}")
    print(f"rewrote {rewrite_results()}")
