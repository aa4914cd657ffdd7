"""Result cards: what a report found, in front of it.

A notebook ends with a cell tagged ``result-card`` that calls :func:`show_card`: the question
the report answers, the answer in a sentence or two, its key figures (against Interpolation
and the paper where they apply), met or missed against the study's targets, and the budget it
rests on. The card is written to ``card.json`` in the notebook's data folder and displayed;
publishing (:mod:`motion_transition.study.reports`) moves the tagged cell to the top of the
report, and the index shows each card's answer beside its report's link.
"""

from __future__ import annotations

import html
import json
from pathlib import Path

import numpy as np

from motion_transition.study.paper_figures import PAPER_LENGTHS, PAPER_TABLE1
from motion_transition.util import atomic

CARD_TAG = "result-card"
CARD_FILE = "card.json"

_CELL = "text-align:left;padding:0.15em 0.8em 0.15em 0"  # notebook CSS right-aligns table cells
_STYLE = ("border:1px solid #b6c2cf;border-left:6px solid #2f6feb;border-radius:4px;padding:0.7em 1em;"
          "margin:0.5em 0 1.2em 0;background:#f6f8fa;max-width:60em")


def slash_join(values, fmt: str = ".2f") -> str:
    """Figures at several lengths as one cell, ``"0.54 / 0.37 / 0.40"`` (None as a dash)."""
    return " / ".join("–" if v is None else format(v, fmt) for v in values)


def card(question: str, answer: str, figures=None, targets=None, budget: str = "") -> dict:
    """A card as plain values. ``figures``: ``[(name, value text)]``; ``targets``:
    ``[(target, "met" | "missed" | "not measured", detail)]``; ``budget``: one sentence."""
    return {"question": question, "answer": answer, "figures": [list(f) for f in (figures or [])],
            "targets": [list(t) for t in (targets or [])], "budget": budget}


def card_html(entry: dict) -> str:
    """The card as an HTML block (no script, no resource from outside the page)."""
    esc = html.escape
    parts = [f'<div class="result-card" style="{_STYLE}">',
             f'<div style="font-size:0.85em;color:#57606a">{esc(entry["question"])}</div>',
             f'<div style="font-size:1.1em;margin:0.3em 0 0.5em 0"><b>{esc(entry["answer"])}</b></div>']
    if entry["figures"]:
        rows = "".join(f'<tr><td style="{_CELL}">{esc(name)}</td><td style="{_CELL}">{esc(value)}</td></tr>'
                       for name, value in entry["figures"])
        parts.append(f'<table style="font-size:0.9em">{rows}</table>')
    if entry["targets"]:
        colour = {"met": "#1a7f37", "missed": "#cf222e"}
        rows = "".join(f'<tr><td style="{_CELL}">{esc(target)}</td><td style="{_CELL};color:{colour.get(state, "#57606a")}">'
                       f'<b>{esc(state)}</b></td><td style="{_CELL}">{esc(detail)}</td></tr>'
                       for target, state, detail in entry["targets"])
        parts.append(f'<table style="font-size:0.9em;margin-top:0.4em"><tr><th style="{_CELL}">target</th><th></th>'
                     f'<th></th></tr>{rows}</table>')
    if entry["budget"]:
        parts.append(f'<div style="font-size:0.85em;color:#57606a;margin-top:0.4em">{esc(entry["budget"])}</div>')
    parts.append("</div>")
    return "".join(parts)


def show_card(out, question: str, answer: str, figures=None, targets=None, budget: str = "") -> dict:
    """Write the card to ``out/card.json`` and display it (in a notebook); returns it."""
    entry = card(question, answer, figures, targets, budget)
    atomic.write_text(Path(out) / CARD_FILE, json.dumps(entry, indent=1) + "\n")
    try:
        from IPython.display import HTML, display
    except ImportError:  # outside a notebook the file is the card
        return entry
    display(HTML(card_html(entry)))
    return entry


def read_card(data_dir) -> dict | None:
    """The card a report left in its data folder, or None."""
    path = Path(data_dir) / CARD_FILE
    if not path.is_file():
        return None
    try:
        entry = json.loads(path.read_text(encoding="utf-8"))
    except (OSError, ValueError):
        return None
    return entry if isinstance(entry, dict) and "answer" in entry else None


def card_first(nb):
    """``nb``'s cells with those tagged :data:`CARD_TAG` moved after its title cell (in place;
    returns ``nb``)."""
    cells = nb.cells
    tagged = [c for c in cells if CARD_TAG in c.get("metadata", {}).get("tags", [])]
    if not tagged:
        return nb
    rest = [c for c in cells if not any(c is t for t in tagged)]
    has_title = rest and rest[0].cell_type == "markdown" and rest[0].source.lstrip().startswith("#")
    at = 1 if has_title else 0
    nb.cells = rest[:at] + tagged + rest[at:]
    return nb


def benchmark_ratios(results: dict) -> tuple[list, list, list]:
    """(lengths, L2P over Interpolation's, foot skate over the ground truth's) at the paper's
    lengths that ``results`` (``benchmark.evaluate``'s form) holds; a ratio without its
    ground truth is None."""
    model, interp = results.get("model", {}), results.get("interp", {})
    truth = results.get("ground_truth", {}).get("foot_skate", {})
    lengths = [str(n) for n in PAPER_LENGTHS if str(n) in model.get("L2P", {})]
    ratio = [model["L2P"][n] / interp["L2P"][n] for n in lengths]
    skate = [model["foot_skate"][n] / truth[n] if truth.get(n) else None for n in lengths]
    return lengths, ratio, skate


def paper_ratios(lengths) -> tuple[list, list]:
    """The paper's method on LaFAN1 at ``lengths`` (Table 1): L2P over Interpolation's and foot
    skate over the ground truth's (None at a length the paper does not report)."""
    method, interp, truth = PAPER_TABLE1["paper"], PAPER_TABLE1["interp"], PAPER_TABLE1["ground_truth"]["foot_skate"]
    at = {n: k for k, n in enumerate(PAPER_LENGTHS)}
    l2p = [method["L2P"][at[int(n)]] / interp["L2P"][at[int(n)]] if int(n) in at else None for n in lengths]
    skate = [method["foot_skate"][at[int(n)]] / truth[at[int(n)]] if int(n) in at else None for n in lengths]
    return l2p, skate


# The study's own targets for the released pair on the benchmark (the paper sets none): L2P at
# 30 frames within 0.40 of Interpolation's (the paper's method is at 0.48 of it on LaFAN1), the
# last frame within 2.5 cm of the target at 30 frames, foot skate within 1.5 times the ground
# truth's (the paper's method: 1.5 / 2.4 / 3.3 times on LaFAN1).
EVALUATION_TARGETS = {"l2p_over_interpolation_at_30": 0.40, "arrival_cm_at_30": 2.5, "foot_skate_over_truth": 1.5}


def evaluation_card(results: dict, trained: dict) -> dict:
    """The result card of notebook 03 from its benchmark ``results`` (``benchmark.evaluate``)
    and the sampler's ``trained`` record (iterations, fraction of the paper's, hours, batch)."""
    model, interp = results["model"], results["interp"]
    lengths, ratio, skate = benchmark_ratios(results)
    paper_ratio = paper_ratios(lengths)[0]
    skate = [s for s in skate if s is not None]
    joined = slash_join
    answer = (f"L2P {joined(ratio)} of Interpolation's at {' / '.join(lengths)} frames (the paper on LaFAN1: "
              f"{joined(paper_ratio)}); its feet skate {joined(skate, '.1f')}× the ground truth's.")
    figures = [("L2P, the sampler against Interpolation", f"{joined(model['L2P'][n] for n in lengths)} against "
                f"{joined(interp['L2P'][n] for n in lengths)}"),
               ("arrival (cm), the sampler against Interpolation",
                f"{joined(model['arrival_cm'][n] for n in lengths)} against {joined(interp['arrival_cm'][n] for n in lengths)}")]
    targets = []
    if "30" in model["L2P"]:
        at30 = model["L2P"]["30"] / interp["L2P"]["30"]
        goal = EVALUATION_TARGETS["l2p_over_interpolation_at_30"]
        targets.append((f"L2P at 30 frames ≤ {goal:.2f} of Interpolation's", "met" if at30 <= goal else "missed",
                        f"{at30:.3f}"))
        arrival, goal = model["arrival_cm"]["30"], EVALUATION_TARGETS["arrival_cm_at_30"]
        targets.append((f"arrival at 30 frames ≤ {goal} cm", "met" if arrival <= goal else "missed", f"{arrival:.2f} cm"))
    if skate:
        goal = EVALUATION_TARGETS["foot_skate_over_truth"]
        targets.append((f"foot skate ≤ {goal}× the ground truth's", "met" if max(skate) <= goal else "missed",
                        f"{min(skate):.1f}–{max(skate):.1f}×"))
    budget = (f"{trained['iterations']:,} sampler iterations at batch {trained['batch_size']} "
              f"({100 * trained['fraction_of_paper']:.2f} % of the paper's {trained['paper_iterations']:,}), "
              f"{trained['training_hours']:.1f} h of training on {trained['dataset']}.")
    return card("How close are the released manifold and sampler to the ground truth, against Interpolation and "
                "the paper?", answer, figures, targets, budget)


def manifold_card(summary: dict) -> dict:
    """The result card of notebook 01 (keyword arguments of :func:`show_card`) from the summary
    it writes: how far the decoder's rollouts drift from held-out motion against a
    constant-velocity guess, how much its legs skate against the ground truth's, how much of its
    latent space it uses, and the budget against the paper's 50,000 iterations."""
    evaluation, iterations = summary["evaluation"], summary["iterations"]
    error = evaluation["position_error_cm"]
    last = evaluation["horizons"][1]
    skate = evaluation["foot_skate_cm_per_frame"]
    active, latent = len(evaluation["active_dimensions"]), summary["model"]["latent_size"]
    answer = (f"Rolled out {last} frames on the test split, the posterior decoder stays within "
              f"{error['posterior']['last']:.1f} cm of the legs (prior z: {error['prior']['last']:.1f} cm; a "
              f"constant-velocity guess drifts {error['constant_velocity']['last']:.0f} cm); its feet skate "
              f"{skate['posterior'] / skate['ground_truth']:.1f}× the ground truth's, with {active} of {latent} latent "
              f"dimensions in use.")
    figures = [("leg position error at 1 / %d frames (cm), posterior z" % last,
                f"{error['posterior']['first']:.2f} / {error['posterior']['last']:.2f}"),
               ("foot skate (cm/frame): posterior / prior / ground truth",
                slash_join((skate["posterior"], skate["prior"], skate["ground_truth"]), ".3f")),
               ("KL over all dimensions (nats)", f"{evaluation['kl_total']:.1f}")]
    hardware = summary.get("hardware", {})
    budget = (f"{iterations['steps_done']:,} iterations of batch {iterations['batch_size']} "
              f"({iterations['percent_of_paper_50000']:.1f} % of the paper's 50,000), "
              f"{iterations['elapsed_seconds'] / 60:.0f} min of training on {hardware.get('processor', 'a CPU')} "
              f"({summary['dataset']}).")
    return {"question": "Does the manifold's decoder reproduce held-out motion, and with feet that stay put?",
            "answer": answer, "figures": figures, "budget": budget}


def data_card(summary: dict, baselines: dict) -> dict:
    """The result card of notebook 00 (keyword arguments of :func:`show_card`) from its summary
    and the baselines it scored: what the data set holds, how it is split, and how hard the
    benchmark's windows are for Interpolation and for standing still."""
    lengths = [str(n) for n in (5, 15, 30) if str(n) in baselines["interp"]["L2P"]]
    interp, zero = baselines["interp"]["L2P"], baselines["zerovel"]["L2P"]
    minutes = summary["duration_min"]
    answer = (f"{summary['clips']:,} clips, {minutes['total']:.0f} min of motion ({summary['joints']} joints) in "
              f"{len(summary['contents'])} contents × {len(summary['styles'])} styles; {summary['train_clips']:,} clips "
              f"train, {summary['test_clips']:,} test. On the {summary['benchmark_test_windows']} test windows "
              f"Interpolation reaches L2P {slash_join(interp[n] for n in lengths)} at {' / '.join(lengths)} frames.")
    figures = [("training / test minutes", f"{minutes['train']:.1f} / {minutes['test']:.1f}"),
               ("L2P of standing still (zero velocity)", slash_join(zero[n] for n in lengths)),
               ("ground-truth foot skate (cm/frame)",
                slash_join(baselines.get("ground_truth", {}).get("foot_skate", {}).get(n) for n in lengths)),
               ("windows of 65 frames at 40: train / test",
                f"{summary['windows_65_at_40']['train']:,} / {summary['windows_65_at_40']['test']:,}")]
    return {"question": "What motion does the study learn from, and how hard is its benchmark?", "answer": answer,
            "figures": figures, "budget": f"{summary['dataset']}; no training in this report."}


SWEEP_NOTE = " One run: the sweep's page judges the configuration against the method over its seeds."


def variant_card(summary: dict, question: str = "What does this one run reach at the sweep's budget?",
                 note: str = SWEEP_NOTE, against_paper: bool = False) -> dict:
    """The card of one sampler run (a sweep's variant; notebook 02's own run): its figures
    against Interpolation and the ground truth, and its budget; with ``against_paper``, the
    paper's method's ratios on LaFAN1 beside them (another data set: ratios, not figures)."""
    bench = summary.get("benchmark", {})
    model, interp = bench.get("model", {}), bench.get("interp", {})
    lengths, ratio, skate = benchmark_ratios(bench)
    if not lengths:
        raise ValueError("the variant's summary has no benchmark figures")
    answer = (f"L2P {slash_join(ratio)} of Interpolation's at {' / '.join(lengths)} frames; its feet skate "
              f"{slash_join(skate, '.1f')}× the ground truth's.{note}")
    figures = [("L2P, this run against Interpolation",
                f"{slash_join(model['L2P'][n] for n in lengths)} against {slash_join(interp['L2P'][n] for n in lengths)}")]
    if model.get("arrival_cm"):
        figures.append(("last frame to target (cm), against Interpolation",
                        f"{slash_join(model['arrival_cm'][n] for n in lengths)} against "
                        f"{slash_join(interp['arrival_cm'][n] for n in lengths)}"))
    if against_paper:
        paper, paper_skate = paper_ratios(lengths)
        figures.append(("the paper's method on LaFAN1 (another data set): L2P / Interpolation's; foot skate / "
                        "the ground truth's", f"{slash_join(paper)}; {slash_join(paper_skate, '.1f')}"))
    return card(question, answer, figures, budget=budget_sentence(summary))


def budget_sentence(summary: dict) -> str:
    """The run's budget in a sentence: iterations against the plan and the paper's schedule,
    training time, where it trained; the parts the summary lacks are left out."""
    schedule = summary.get("schedule", {})
    done, planned = schedule.get("iterations_done"), schedule.get("iterations_planned")
    if done is None:
        return ""
    parts = [f"{done:,}" + (f" of {planned:,}" if planned else "") + " iterations"
             + (f" of batch {schedule['batch_size']}" if schedule.get("batch_size") else "")]
    if schedule.get("fraction_of_paper") is not None and schedule.get("paper_iterations"):
        parts[0] += f" ({100 * schedule['fraction_of_paper']:.2f} % of the paper's {schedule['paper_iterations']:,})"
    if schedule.get("training_seconds"):
        hardware = schedule.get("hardware") or {}
        where = f" on {hardware['processor']}, {hardware.get('torch_threads', '?')} thread(s)" \
            if hardware.get("processor") else ""
        parts.append(f"{schedule['training_seconds'] / 60.0:.1f} min of training{where}")
    return ", ".join(parts) + "."


def speed_card(summary, minutes_per_run: float, hardware: dict, reference: str = "reference") -> dict:
    """The result card of notebook 06 (keyword arguments of :func:`show_card`) from its summary
    table (:func:`motion_transition.training.speed.summarise`): which speed setting reaches the
    lowest loss in the same wall-clock minutes, against the reference loop, and how many
    iterations a second each runs."""
    from motion_transition.training.speed import LAST_QUARTER, LAST_QUARTER_ERROR

    rows = summary.set_index("run")
    best = rows[LAST_QUARTER].idxmin()
    ref, top = rows.loc[reference], rows.loc[best]
    # The difference against its standard error: a batch's loss is noisy, so a lower mean over
    # the last quarter may be the draw of the batches and not the setting.
    spread = float(np.hypot(ref[LAST_QUARTER_ERROR], top[LAST_QUARTER_ERROR]))
    within = ref[LAST_QUARTER] - top[LAST_QUARTER] < 2 * spread
    where = f"{hardware.get('processor', 'an unrecorded CPU')} ({hardware.get('cpu_count', '?')} cores)"
    if best == reference:
        fastest = rows["iterations/s"].idxmax()
        answer = (f"None beats the reference loop: its {ref[LAST_QUARTER]:.3f} over the last quarter of "
                  f"{minutes_per_run:g} minutes is the lowest; the fastest setting, {fastest}, reaches "
                  f"{rows.loc[fastest, LAST_QUARTER]:.3f}.")
    else:
        answer = (f"{best} reaches the lowest loss: {top[LAST_QUARTER]:.3f} over the last quarter of "
                  f"{minutes_per_run:g} minutes, against the reference's {ref[LAST_QUARTER]:.3f} "
                  f"({top[LAST_QUARTER] / ref[LAST_QUARTER]:.2f}×), at {top['iterations/s'] / ref['iterations/s']:.2f}× "
                  f"its iterations a second and {top['batch'] / ref['batch']:g}× its batch"
                  + (f"; within two standard errors ({2 * spread:.3f}) of it, so no clear gain." if within else "."))
    figures = [(f"{name}: loss (last quarter) ± its standard error, iterations",
                f"{row[LAST_QUARTER]:.3f} ± {row[LAST_QUARTER_ERROR]:.3f}, {int(row['iterations']):,}")
               for name, row in rows.iterrows()]
    budget = (f"{len(rows)} runs of {minutes_per_run:g} min each from scratch on {where}; each "
              f"{100 * rows['fraction of paper'].max():.2g} % or less of the paper's iterations, so this compares "
              f"how fast training starts, not where it ends.")
    return {"question": "Which speed setting lowers the sampler's loss most per wall-clock minute on this CPU?",
            "answer": answer, "figures": figures, "budget": budget}
