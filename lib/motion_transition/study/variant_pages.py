"""A sweep variant's page: its result card, its figures against Interpolation and the ground
truth, one small loss figure and its settings, rendered from the files it committed.

A variant's full notebook-02 report weighs 0.5-0.7 MB and mostly repeats the released sampler's
report; what a reader of a sweep needs from one run is its numbers and whether it trained as
planned. The page is built from ``<variant>_data/`` alone (``summary.json``, ``losses.csv``,
``sweep_done.json``), so any committed variant can be rendered again without its run folder,
and the page carries no script and nothing from the internet.

Judging a variant against the method is the sweep's page's work (the effect rule over seeds);
this page states one run's figures and says so.
"""

from __future__ import annotations

import base64
import html
import io
import json
import threading
from pathlib import Path

import pandas as pd

from motion_transition.study.cards import card, card_html, slash_join
from motion_transition.study.paper_figures import PAPER_LENGTHS, PAPER_TABLE1
from motion_transition.util import atomic

DONE_MARKER = "sweep_done.json"
_DRAWING = threading.Lock()
LENGTHS = ("5", "15", "30", "45")
_STYLE = """<style>
body{font-family:-apple-system,"Segoe UI",Helvetica,Arial,sans-serif;margin:2em auto;max-width:62em;color:#1f2328;
line-height:1.45;padding:0 1em}
h1{font-size:1.6em;margin-bottom:0.2em}h2{font-size:1.2em;margin-top:1.6em;border-bottom:1px solid #d0d7de}
table.figures{border-collapse:collapse;font-size:0.92em}table.figures td,table.figures th{padding:0.2em 0.7em;
border-bottom:1px solid #eaeef2;text-align:right}table.figures th:first-child,table.figures td:first-child{text-align:left}
.note{color:#57606a;font-size:0.9em}img{max-width:100%}details{margin-top:0.6em}
</style>"""


def _read_json(path: Path) -> dict:
    try:
        return json.loads(path.read_text(encoding="utf-8"))
    except (OSError, ValueError) as error:
        raise ValueError(f"{path}: not a readable JSON file ({error})") from None


def _figures_table(benchmark: dict) -> pd.DataFrame:
    """Benchmark figures as rows (metric, method) and columns (lengths)."""
    names = {"model": "this variant", "interp": "Interpolation", "ground_truth": "ground truth"}
    units = {"L2P": "L2P", "L2Q": "L2Q", "NPSS": "NPSS", "foot_skate": "foot skate (cm/frame)",
             "arrival_cm": "last frame to target (cm)"}
    rows = {}
    for metric, label in units.items():
        for method in ("model", "interp", "ground_truth"):
            values = benchmark.get(method, {}).get(metric)
            if values:  # NPSS is a hundredth of the others: one more digit
                digits = 4 if metric == "NPSS" else 3
                rows[(label, names[method])] = {f"{n} frames": f"{values[n]:.{digits}f}" for n in LENGTHS if n in values}
    table = pd.DataFrame.from_dict(rows, orient="index")
    table.index = pd.MultiIndex.from_tuples(table.index, names=["figure", "method"])
    return table


def _table_html(table: pd.DataFrame, digits: int = 3) -> str:
    return table.to_html(classes="figures", float_format=lambda v: f"{v:.{digits}f}", na_rep="–", border=0)


def _loss_figure(losses_csv: Path) -> str:
    """The training loss against iterations (the raw points faint, a running mean over them) as
    an embedded PNG, or "" when the run logged none."""
    if not losses_csv.is_file():
        return ""
    log = pd.read_csv(losses_csv)
    if log.empty or "loss" not in log or "step" not in log:
        return ""
    from matplotlib.figure import Figure

    with _DRAWING:  # matplotlib's text layout is not thread-safe, and a sweep lands variants from threads
        return _draw_losses(log, Figure(figsize=(7.0, 2.4), dpi=96))


def _draw_losses(log: pd.DataFrame, fig) -> str:
    ax = fig.subplots()
    ax.plot(log["step"], log["loss"], color="#8c959f", alpha=0.35, linewidth=0.8, label="logged")
    window = max(1, len(log) // 20)
    ax.plot(log["step"], log["loss"].rolling(window, min_periods=1).mean(), color="#0969da", linewidth=1.6,
            label=f"running mean of {window}")
    ax.set_xlabel("iteration")
    ax.set_ylabel("loss (weighted sum)")
    ax.set_yscale("log")
    ax.legend(loc="upper left", bbox_to_anchor=(1.01, 1.0), frameon=False, fontsize=8)
    ax.spines[["top", "right"]].set_visible(False)
    fig.tight_layout()
    buffer = io.BytesIO()
    fig.savefig(buffer, format="png")
    encoded = base64.b64encode(buffer.getvalue()).decode("ascii")
    return f'<img alt="training loss of the variant" src="data:image/png;base64,{encoded}">'


SWEEP_NOTE = " One run: the sweep's page judges the configuration against the method over its seeds."


def variant_card(summary: dict, question: str = "What does this one run reach at the sweep's budget?",
                 note: str = SWEEP_NOTE, against_paper: bool = False) -> dict:
    """The card of one sampler run (a sweep's variant; notebook 02's own run): its figures
    against Interpolation and the ground truth, and its budget; with ``against_paper``, the
    paper's method's ratios on LaFAN1 beside them (another data set: ratios, not figures)."""
    bench = summary.get("benchmark", {})
    model, interp = bench.get("model", {}), bench.get("interp", {})
    truth = bench.get("ground_truth", {}).get("foot_skate", {})
    lengths = [str(n) for n in PAPER_LENGTHS if str(n) in model.get("L2P", {})]
    if not lengths:
        raise ValueError("the variant's summary has no benchmark figures")
    ratio = [model["L2P"][n] / interp["L2P"][n] for n in lengths]
    skate = [model["foot_skate"][n] / truth[n] if truth.get(n) else None for n in lengths]
    answer = (f"L2P {slash_join(ratio)} of Interpolation's at {' / '.join(lengths)} frames; its feet skate "
              f"{slash_join(skate, '.1f')}× the ground truth's.{note}")
    figures = [("L2P, this run against Interpolation",
                f"{slash_join(model['L2P'][n] for n in lengths)} against {slash_join(interp['L2P'][n] for n in lengths)}")]
    if model.get("arrival_cm"):
        figures.append(("last frame to target (cm), against Interpolation",
                        f"{slash_join(model['arrival_cm'][n] for n in lengths)} against "
                        f"{slash_join(interp['arrival_cm'][n] for n in lengths)}"))
    if against_paper:
        method, interp_paper = PAPER_TABLE1["paper"], PAPER_TABLE1["interp"]
        truth_paper = PAPER_TABLE1["ground_truth"]["foot_skate"]
        paper = dict(zip(PAPER_LENGTHS, (m / i for m, i in zip(method["L2P"], interp_paper["L2P"]))))
        paper_skate = dict(zip(PAPER_LENGTHS, (m / t for m, t in zip(method["foot_skate"], truth_paper))))
        figures.append(("the paper's method on LaFAN1 (another data set): L2P / Interpolation's; foot skate / "
                        "the ground truth's", f"{slash_join(paper.get(int(n)) for n in lengths)}; "
                                              f"{slash_join((paper_skate.get(int(n)) for n in lengths), '.1f')}"))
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


# Column and level names of the summary's tables, as a reader reads them (units included).
READABLE_NAMES = {"foot_skate": "foot skate (cm/frame)", "arrival_cm": "last frame to target (cm)",
                  "last_frame_to_target_cm": "last frame to target (cm)", "frames_late": "frames late",
                  "target_distance_cm": "target distance (cm)", "last_step_cm": "last step (cm)",
                  "travel_windows": "windows that travel", "interp": "Interpolation", "model": "the sampler",
                  "ground_truth": "ground truth", "zerovel": "zero velocity"}


def readable(table: pd.DataFrame) -> pd.DataFrame:
    """``table`` with its column names and index labels in :data:`READABLE_NAMES`' words, and
    its ``speed`` level or column (``"0.666667x"``) as ``0.67×``."""
    out = table.rename(columns=READABLE_NAMES, index=READABLE_NAMES)
    if "speed" in (out.index.names or []):
        out = out.rename(index=_speed, level="speed")
    if "speed" in out.columns:
        out["speed"] = out["speed"].map(_speed)
    return out


def _speed(text) -> str:
    """``"0.666667x"`` as ``"0.67×"``: the summary's speed factor, readable."""
    try:
        return f"{float(str(text).rstrip('x')):.2f}".rstrip("0").rstrip(".") + "×"
    except ValueError:
        return str(text)


def _changed_duration_table(rows: list) -> str:
    if not rows:
        return ""
    frame = pd.DataFrame(rows)
    keep = [c for c in ("frames", "speed", "method", "foot_skate", "last_frame_to_target_cm", "frames_late") if c in frame]
    frame = frame[keep].rename(columns={"foot_skate": "foot skate (cm/frame)", "frames_late": "frames late",
                                        "last_frame_to_target_cm": "last frame to target (cm)"})
    frame["method"] = frame["method"].map({"model": "this variant", "interp": "Interpolation"}).fillna(frame["method"])
    if "speed" in frame:
        frame["speed"] = frame["speed"].map(_speed)
    return _table_html(frame.set_index(["frames", "speed", "method"]), 2)


def render_variant_page(data_dir, sweep: str, variant: str, description: str = "", links=None) -> str:
    """The page of ``variant`` of ``sweep`` from its data folder (see the module docstring).
    ``links``: ``[(text, relative href)]`` above the title; by default the sweep's index and the
    study's (a sweep's pages sit in ``reports/<dataset>/ablations/<sweep>/``)."""
    data_dir = Path(data_dir)
    summary = _read_json(data_dir / "summary.json")
    marker = _read_json(data_dir / DONE_MARKER) if (data_dir / DONE_MARKER).is_file() else {}
    esc = html.escape
    entry = variant_card(summary)
    parts = ["<!DOCTYPE html><html lang=\"en\"><head><meta charset=\"utf-8\">",
             f"<title>{esc(sweep)} / {esc(variant)}</title>{_STYLE}</head><body>",
             '<p class="note">' + " · ".join(f'<a href="{esc(href)}">{esc(text)}</a>' for text, href in
                                             (links or [(f"the {sweep} sweep", "index.html"),
                                                        ("the study", "../../index.html")])) + "</p>",
             f"<h1>{esc(sweep)} / {esc(variant)}</h1>",
             f"<p>{esc(description)}</p>" if description else "", card_html(entry),
             "<h2>The benchmark</h2>",
             f'<p class="note">{esc(str(summary.get("benchmark", {}).get("n_windows", "?")))} test windows; L2P on '
             "global positions z-scored with the training statistics, NPSS by the benchmark's definition, foot "
             "skate the foot's horizontal speed weighted by its height (notebook 03 defines each).</p>",
             _table_html(_figures_table(summary.get("benchmark", {})))]
    changed = _changed_duration_table(summary.get("changed_duration", []))
    if changed:
        parts += ["<h2>The 30-frame transition asked for in other durations</h2>", changed]
    figure = _loss_figure(data_dir / "losses.csv")
    if figure:
        parts += ["<h2>Training</h2>", figure]
    settings = pd.Series({k: json.dumps(v) for k, v in sorted(summary.get("config", {}).items())}, name="value")
    parts += ["<details><summary>The sampler's settings</summary>",
              settings.to_frame().to_html(classes="figures", border=0), "</details>"]
    provenance = {k: marker[k] for k in ("date", "trained_in", "copied_from", "notebook_sha256", "wall_s") if k in marker}
    if provenance:
        rows = "".join(f"<tr><td>{esc(k)}</td><td>{esc(str(v))}</td></tr>" for k, v in provenance.items())
        parts += ["<details><summary>Provenance</summary>", f'<table class="figures">{rows}</table>', "</details>"]
    parts.append("</body></html>\n")
    return "".join(parts)


def write_variant_page(data_dir, html_path, sweep: str, variant: str, description: str = "", links=None) -> Path:
    """Render :func:`render_variant_page` into ``html_path`` (replaced whole, never half-written;
    a path that exists and is not a regular file is refused)."""
    html_path = Path(html_path)
    if html_path.exists() and not html_path.is_file():
        raise ValueError(f"{html_path}: exists and is not a regular file; not replaced")
    page = render_variant_page(data_dir, sweep, variant, description, links)
    atomic.write_text(html_path, page)
    return html_path


def write_experiment_pages(dataset_dir) -> list[Path]:
    """The same page for each sampler experiment of a data set (``experiments/<name>/02_sampler``,
    a one-off run that decided a recipe choice): rendered from its data folder, in place of the
    full notebook report. Returns the pages written."""
    pages = []
    for data_dir in sorted(Path(dataset_dir).glob("experiments/*/02_sampler_data")):
        if not (data_dir / "summary.json").is_file():
            continue
        name = data_dir.parent.name
        pages.append(write_variant_page(data_dir, data_dir.parent / "02_sampler.html", "experiment", name,
                                        f"the sampler experiment {name} (docs/results.md says what it decided)",
                                        links=[("the study", "../../index.html")]))
    return pages


def main(argv=None) -> int:
    import argparse

    parser = argparse.ArgumentParser(prog="python -m motion_transition.study.variant_pages",
                                     description="Write the sampler experiments' pages of a data set's reports "
                                                 "from their data folders (the sweeps' own: sweeps --render-pages).")
    parser.add_argument("dataset_dir", help="a data set's reports, e.g. reports/bandai-namco-2")
    args = parser.parse_args(argv)
    if not Path(args.dataset_dir).is_dir():
        parser.error(f"{args.dataset_dir}: no such reports folder")
    pages = write_experiment_pages(args.dataset_dir)
    print(f"wrote {len(pages)} experiment page(s) under {args.dataset_dir}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
