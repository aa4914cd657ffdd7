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

from motion_transition.study.cards import card, card_html, manifold_card, variant_card
from motion_transition.study.training_plots import mark_stages, training_curves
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


def _loss_figure(losses_csv: Path, stages: bool = False, ramp=None) -> str:
    """The training loss against iterations (the raw points faint, a running mean over them) as
    an embedded PNG, or "" when the run logged none."""
    if not losses_csv.is_file():
        return ""
    log = pd.read_csv(losses_csv)
    if log.empty or "loss" not in log or "step" not in log:
        return ""
    from matplotlib.figure import Figure

    with _DRAWING:  # matplotlib's text layout is not thread-safe, and a sweep lands variants from threads
        return _draw_losses(log, Figure(figsize=(7.0, 2.4), dpi=96), stages, ramp)


def _draw_losses(log: pd.DataFrame, fig, stages: bool = False, ramp=None) -> str:
    ax = fig.subplots()
    window = training_curves(ax, log, ["loss"], ylabel="loss (weighted sum)")
    if stages:  # the manifold's stage 2 adds terms to the total: its jump is the boundary, not a divergence
        mark_stages(ax, log, {2: "stage 2"})
    if ramp:  # scheduled sampling feeds the decoder its own output more and more: the loss rises by design
        ax.axvspan(*ramp, color="#f2cc60", alpha=0.25, linewidth=0)
    ax.set_title(f"faint: each logged point; line: running mean of {window}", fontsize=8, loc="left")
    ax.spines[["top", "right"]].set_visible(False)
    fig.tight_layout()
    buffer = io.BytesIO()
    fig.savefig(buffer, format="png")
    encoded = base64.b64encode(buffer.getvalue()).decode("ascii")
    return f'<img alt="training loss of the variant" src="data:image/png;base64,{encoded}">'


# Column and level names of the summary's tables, as a reader reads them (units included).
READABLE_NAMES = {"foot_skate": "foot skate (cm/frame)", "arrival_cm": "last frame to target (cm)",
                  "last_frame_to_target_cm": "last frame to target (cm)", "frames_late": "frames late",
                  "target_distance_cm": "target distance (cm)", "last_step_cm": "last step (cm)",
                  "travel_windows": "windows that travel", "interp": "Interpolation", "model": "the sampler",
                  "ground_truth": "ground truth", "zerovel": "zero velocity", "L2P": "L2P", "hip": "hip (cm)",
                  "toes (world)": "toes in the world (cm)", "toes (relative to the hip)": "toes relative to the hip (cm)",
                  "n_windows": "windows", "seconds": "seconds (to generate)"}


def readable(table: pd.DataFrame, names=None) -> pd.DataFrame:
    """``table`` with its column names and index labels in :data:`READABLE_NAMES`' words (and
    ``names``' where given), and its ``speed`` level or column (``"0.666667x"``) as ``0.67×``."""
    words = {**READABLE_NAMES, **(names or {})}
    out = table.rename(columns=words, index=words)
    if "speed" in (out.index.names or []):
        out = out.rename(index=_speed, level="speed")
    if "speed" in out.columns:
        out["speed"] = out["speed"].map(_speed)
    out.index = out.index.set_names([words.get(name, name) for name in out.index.names])
    return out


def tidy(table: pd.DataFrame, digits: int = 3, index=None, names=None) -> pd.DataFrame:
    """``table`` as a report shows it: rounded to ``digits``, ``index`` (columns) as its row
    labels instead of a 0, 1, 2 ... index, rows and columns that hold no figure dropped, the
    names in :func:`readable`'s words, and an empty cell as a dash."""
    if index:
        table = table.set_index(list(index))
    table = table.dropna(axis=0, how="all").dropna(axis=1, how="all")
    return readable(table.round(digits), names).astype(object).fillna("–")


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
    frame = readable(frame[keep].set_index(["frames", "speed", "method"]), {"model": "this variant"})
    return _table_html(frame, 2)


def render_variant_page(data_dir, sweep: str, variant: str, description: str = "", links=None) -> str:
    """The page of ``variant`` of ``sweep`` from its data folder (see the module docstring).
    ``links``: ``[(text, relative href)]`` above the title; by default the sweep's index and the
    study's (a sweep's pages sit in ``reports/<dataset>/ablations/<sweep>/``)."""
    data_dir = Path(data_dir)
    summary = _read_json(data_dir / "summary.json")
    marker = _read_json(data_dir / DONE_MARKER) if (data_dir / DONE_MARKER).is_file() else {}
    esc = html.escape
    entry = variant_card(summary)
    parts = [_page_head(f"{sweep} / {variant}", description, links or [(f"the {sweep} sweep", "index.html"),
                                                                        ("the study", "../../index.html")]),
             card_html(entry),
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
    return _write_page(html_path, render_variant_page(data_dir, sweep, variant, description, links))


def _page_head(title: str, description: str, links) -> str:
    """A light page's start: its title, the row of links above it and its one-line description."""
    esc = html.escape
    return "".join(["<!DOCTYPE html><html lang=\"en\"><head><meta charset=\"utf-8\">",
                    f"<title>{esc(title)}</title>{_STYLE}</head><body>",
                    '<p class="note">' + " · ".join(f'<a href="{esc(href)}">{esc(text)}</a>' for text, href in links)
                    + "</p>", f"<h1>{esc(title)}</h1>", f"<p>{esc(description)}</p>" if description else ""])


def _write_page(html_path, page: str) -> Path:
    """``page`` into ``html_path``, replaced whole; a path that is not a regular file is refused."""
    html_path = Path(html_path)
    if html_path.exists() and not html_path.is_file():
        raise ValueError(f"{html_path}: exists and is not a regular file; not replaced")
    atomic.write_text(html_path, page)
    return html_path


# Horizons of notebook 01's rollout table a reader compares (frames); the last is its card's.
MANIFOLD_HORIZONS = (1, 5, 10, 25)


def render_manifold_page(data_dir, name: str, description: str = "", links=None) -> str:
    """The page of a manifold experiment (a notebook-01 run) from its data folder alone: its
    card, its rollout error by horizon, its bone-length error and foot skate after each stage,
    its loss with the stage boundary marked, and its settings folded away."""
    data_dir = Path(data_dir)
    summary = _read_json(data_dir / "summary.json")
    esc = html.escape
    parts = [_page_head(f"experiment / {name}", description, links or [("the study", "../../index.html")]),
             card_html(card(**manifold_card(summary)))]
    horizons = data_dir / "horizon_errors.csv"
    if horizons.is_file():
        table = pd.read_csv(horizons, index_col="horizon")
        table = table.loc[[h for h in MANIFOLD_HORIZONS if h in table.index]]
        table.index = [f"{h} frame{'s' if h > 1 else ''}" for h in table.index]
        parts += ["<h2>Leg position error of the rollout (cm)</h2>",
                  '<p class="note">The decoder rolled out on the test split from the posterior z, the prior z, and '
                  "a constant-velocity guess, by frames ahead; the (stage 1) columns are the model before stage 2.</p>",
                  _table_html(readable(table, {"posterior": "posterior z", "prior": "prior z",
                                               "constant_velocity": "constant velocity"}), 2)]
    quality = data_dir / "bone_and_foot_skate.csv"
    if quality.is_file():
        table = pd.read_csv(quality, header=[0, 1], index_col=0)
        table.index.name = None
        parts += ["<h2>Bone-length error and foot skate, after each stage</h2>",
                  _table_html(readable(table, {"posterior": "posterior z", "prior": "prior z",
                                               "constant_velocity": "constant velocity"}), 3)]
    schedule, iterations = summary.get("schedule", {}), summary.get("iterations", {})
    ramp = None
    if schedule.get("ss_epochs") and iterations.get("iterations_per_epoch"):
        start = schedule["ss_epochs"] * iterations["iterations_per_epoch"]
        ramp = (start, 2 * start)
    figure = _loss_figure(data_dir / "losses.csv", stages=True, ramp=ramp)
    if figure:
        parts += ["<h2>Training</h2>", figure]
        if ramp:
            parts.append(f'<p class="note">Shaded: the scheduled-sampling ramp ({ramp[0]:.0f}–{ramp[1]:.0f} it.), '
                         "where the decoder is fed its own predictions more and more often, so its loss rises "
                         "there by design. Dashed: stage 2 adds the foot and bone terms to the total.</p>")
    settings = {**{f"schedule: {k}": v for k, v in summary.get("schedule", {}).items()},
                **{f"model: {k}": v for k, v in summary.get("model", {}).items()},
                "run folder": summary.get("run_dir", "?"), "profile": summary.get("profile", "?")}
    rows = "".join(f"<tr><td>{esc(k)}</td><td>{esc(json.dumps(v))}</td></tr>" for k, v in settings.items())
    parts += ["<details><summary>The manifold's settings</summary>", f'<table class="figures">{rows}</table>',
              "</details>", "</body></html>\n"]
    return "".join(parts)


def write_experiment_pages(dataset_dir) -> list[Path]:
    """A page for each experiment of a data set (``experiments/<name>/02_sampler`` or
    ``01_manifold``, a one-off run that decided a recipe choice): a sampler's as a sweep variant's,
    a manifold's by :func:`render_manifold_page`, each from its data folder, in place of the full
    notebook report. Returns the pages written."""
    pages = []
    for data_dir in sorted(Path(dataset_dir).glob("experiments/*/02_sampler_data")):
        if not (data_dir / "summary.json").is_file():
            continue
        name = data_dir.parent.name
        pages.append(write_variant_page(data_dir, data_dir.parent / "02_sampler.html", "experiment", name,
                                        f"the sampler experiment {name} (docs/results.md says what it decided)",
                                        links=[("the study", "../../index.html")]))
    for data_dir in sorted(Path(dataset_dir).glob("experiments/*/01_manifold_data")):
        if not (data_dir / "summary.json").is_file():
            continue
        name = data_dir.parent.name
        page = render_manifold_page(data_dir, name, f"the manifold experiment {name} (docs/results.md says what "
                                                    "it decided)")
        pages.append(_write_page(data_dir.parent / "01_manifold.html", page))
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
