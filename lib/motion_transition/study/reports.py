"""Publishing a run: the executed notebook as one HTML report with a header cell (revision,
profile, parameters, time), and the report index (``index.json`` and ``index.html``) of a
dataset's folder, merged with the rows earlier runs left."""

import base64
import copy
import datetime
import html
import io
import json
import re
from pathlib import Path

import nbformat
from nbconvert import HTMLExporter

from motion_transition import __version__
from motion_transition.study.cards import card_first, read_card
from motion_transition.util import atomic

# Study notebooks are numbered; other .py files in notebooks/ (helpers) are not run.


# --------------------------------------------------------------------------- publishing



def now_utc():
    """The current time in UTC, to the second, as ISO 8601."""
    return datetime.datetime.now(datetime.timezone.utc).isoformat(timespec="seconds")


def _header_cell(result, revision):
    """A markdown cell that says how the report was made."""
    facts = [
        f"profile `{result.profile}`",
        result.date.replace("T", " ").replace("+00:00", " UTC"),
        f"executed in {result.wall_s:.0f} s (not the training time)",
        f"motion_transition {__version__}",
    ]
    if revision:
        facts.append(f"revision `{revision}`")
    rows = "".join(f"<tr><td><code>{html.escape(key)}</code></td><td><code>{html.escape(_shown(value))}</code></td></tr>"
                   for key, value in sorted(result.parameters.items()))
    text = "\n".join(
        [
            f"*Report of `{result.name}`: " + ", ".join(facts) + f". Its code: `notebooks/{result.name}.py` "
            "(this page shows prose, tables and figures; open the notebook for the code).*",
            "",
            f"<details><summary>Parameters of this run</summary><table><tr><th>parameter</th><th>value</th></tr>"
            f"{rows}</table></details>",
        ]
    )
    return nbformat.v4.new_markdown_cell(text, id="study-run-header")


def _shown(value) -> str:
    """A parameter's value in one table cell, as JSON."""
    return json.dumps(value, sort_keys=True)


def split_title(nb):
    """A copy of ``nb`` whose first Markdown cell, when it opens with a heading followed by more
    text, is two cells: the heading alone, then the rest, so that the result card and the run's
    facts come right under the title, before the introduction."""
    nb = copy.deepcopy(nb)
    cells = nb.cells
    if cells and cells[0].cell_type == "markdown" and cells[0].source.lstrip().startswith("#"):
        title, _, rest = cells[0].source.lstrip().partition("\n")
        if rest.strip():
            cells[0].source = title
            cells.insert(1, nbformat.v4.new_markdown_cell(rest.strip("\n"), id="study-introduction"))
    return nb


def _with_header(nb, header):
    """A copy of ``nb`` with ``header`` after its title cell (or first, without a title)."""
    nb = copy.deepcopy(nb)
    cells = nb.cells
    has_title = cells and cells[0].cell_type == "markdown" and cells[0].source.lstrip().startswith("#")
    cells.insert(1 if has_title else 0, header)
    return nb


def render_html(nb, title):
    """The HTML page of an executed notebook as a report: prose, tables and figures, the code
    left out (it is the notebook's, ``notebooks/<name>.py``), no prompts, images embedded,
    what the run printed to stderr gathered into one folded note at the end
    (:func:`gather_stderr`), nothing loaded from the internet (:func:`offline_html`) and its
    pictures stored compactly (:func:`compress_images`)."""
    exporter = HTMLExporter(exclude_input=True, exclude_input_prompt=True, exclude_output_prompt=True,
                            embed_images=True)
    body, _ = exporter.from_notebook_node(gather_stderr(nb), resources={"metadata": {"name": title}})
    return compress_images(offline_html(body))


# What a run's stderr says about the compiled training step, in a reader's words.
_STDERR_NOTES = (("recompile_limit", "torch.compile reached its recompile limit: the step's forms met after it ran "
                                     "eager, uncompiled (the results are the same; only the speed differs)"),)


def gather_stderr(nb):
    """A copy of ``nb`` whose stderr outputs (warnings, progress lines) are taken out of the cells
    and gathered into one folded note at the end, with a sentence for each known message
    (:data:`_STDERR_NOTES`), so that a report shows no pink blocks between its figures."""
    nb = copy.deepcopy(nb)
    gathered = []
    for cell in nb.cells:
        if cell.cell_type != "code":
            continue
        kept = []
        for output in cell.get("outputs", []):
            if output.get("output_type") == "stream" and output.get("name") == "stderr":
                gathered.append(output.get("text", ""))
            else:
                kept.append(output)
        cell["outputs"] = kept
    if not gathered:
        return nb
    text = "".join(gathered)
    notes = [note for marker, note in _STDERR_NOTES if marker in text]
    lines = text.count("\n") + (not text.endswith("\n"))
    summary = "; ".join(notes) if notes else "warnings and progress lines; none changes a result shown above"
    nb.cells.append(nbformat.v4.new_markdown_cell(
        f"<details><summary>The run printed {lines} line(s) to stderr: {html.escape(summary)}.</summary>"
        f"<pre>{html.escape(text[-20000:])}</pre></details>", id="study-stderr"))
    return nb


_REMOTE = [re.compile(p, re.S | re.I) for p in (
    r"<script[^>]*\bsrc=[\"']https?://[^>]*>\s*</script>",          # require.js, MathJax
    r"<link[^>]*\bhref=[\"']https?://[^>]*>",                       # web fonts, stylesheets
    r"<script type=\"module\">(?:(?!</script>).)*?import\(\"https?://(?:(?!</script>).)*</script>")]  # mermaid
# The animation player's buttons name Font Awesome icons, which are fetched from the internet:
# drawn here with characters every font has, so that the player works offline.
_PLAYER_ICONS = """<style>
.fa { font-style: normal; font-family: sans-serif; }
.fa-flip-horizontal { display: inline-block; transform: scaleX(-1); }
.fa-play:before { content: "\\25B6"; } .fa-pause:before { content: "\\275A\\275A"; }
.fa-step-forward:before { content: "\\25B8|"; } .fa-step-backward:before { content: "|\\25C2"; }
.fa-fast-forward:before { content: "\\25B8\\25B8|"; } .fa-fast-backward:before { content: "|\\25C2\\25C2"; }
.fa-plus:before { content: "+"; } .fa-minus:before { content: "\\2212"; }
</style>"""


def offline_html(page: str) -> str:
    """``page`` with every script, stylesheet and font it would fetch from the internet removed
    (a report is read offline as well as on line), and the player's icons drawn without them."""
    for pattern in _REMOTE:
        page = pattern.sub("", page)
    if "fa fa-" in page:
        page = page.replace("</head>", _PLAYER_ICONS + "\n</head>", 1)
    return page


_EMBEDDED_PNG = re.compile(r"data:image/png;base64,([A-Za-z0-9+/=\\\n]+)")  # an animation breaks its lines: backslash, newline


def _smaller_png(encoded: str) -> str:
    """A figure's PNG with its colours reduced to an adaptive palette of 256 (a plot uses a few
    dozen; antialiased edges keep their look), when that is smaller; else the figure as it was."""
    from PIL import Image

    raw = base64.b64decode(re.sub(r"[\\\s]", "", encoded))
    try:
        image = Image.open(io.BytesIO(raw))
        image.load()
    except (OSError, ValueError):
        return encoded  # not an image PIL reads: leave it alone
    if image.mode not in ("RGB", "RGBA"):
        image = image.convert("RGBA")
    buffer = io.BytesIO()
    image.quantize(256, method=Image.Quantize.FASTOCTREE).save(buffer, format="PNG", optimize=True)
    smaller = buffer.getvalue()
    return base64.b64encode(smaller).decode("ascii") if len(smaller) < len(raw) else encoded


def compress_images(page: str) -> str:
    """``page`` with each embedded PNG (figures, animation frames) stored in fewer bytes by
    :func:`_smaller_png`: the same pictures, at a half to a third of the size."""
    return _EMBEDDED_PNG.sub(lambda m: "data:image/png;base64," + _smaller_png(m.group(1)), page)


def publish(nb, result, dataset_dir, revision, executed_dir):
    """Write the HTML page of an executed notebook into ``dataset_dir`` (the report a reader
    opens, the one form the repository keeps) and the executed notebook itself into
    ``executed_dir`` (``build/executed/<dataset>/``: for opening in Jupyter; not committed,
    since with its embedded animations it doubles the size of every report)."""
    ipynb = Path(executed_dir) / f"{result.name}.ipynb"
    page = dataset_dir / f"{result.name}.html"
    atomic.write_text(ipynb, nbformat.writes(nb))
    shown = card_first(_with_header(split_title(nb), _header_cell(result, revision)))
    atomic.write_text(page, render_html(shown, result.name))
    return ipynb, page


# --------------------------------------------------------------------------- index


def load_index(dataset_dir):
    """The index an earlier run left in ``dataset_dir`` (an empty one if none)."""
    path = Path(dataset_dir) / "index.json"
    if path.is_file():
        return json.loads(path.read_text(encoding="utf-8"))
    return {"dataset": Path(dataset_dir).name, "notebooks": {}}


def index_row(result, previous=None):
    """The index entry of a notebook after ``result``.

    An ok run's row is its own: report, data, parameters. A failed run changes nothing of what
    the repository says about its reports: the row ``previous`` stays as it was, with the
    failure recorded beside it (``last_failure``: :func:`failure_record`), so that a mistaken
    run cannot turn a published report into a "failed" one. A notebook that has no row yet gets
    ``{"status": "failed", "last_failure": ...}``: it has no report.
    """
    if not result.ok:
        row = dict(previous) if previous else {"status": "failed"}
        row["last_failure"] = failure_record(result)
        return row
    row = {
        "status": result.status,
        "date": result.date,
        "wall_s": round(result.wall_s, 1),
        "profile": result.profile,
        "parameters": result.parameters,
    }
    if result.ignored:
        row["ignored"] = result.ignored
    if getattr(result, "revision", None):
        row["revision"] = result.revision
    row.update(html=result.html.name, data_dir=f"{result.data_dir.name}/")
    return row


def failure_record(result):
    """What the index keeps of a failed run: its time, its error in one line, its profile and
    parameters."""
    failure = result.failure
    where = "" if failure.index is None else f"cell {failure.index}: "
    evalue = failure.evalue.strip().splitlines()[0] if failure.evalue.strip() else ""
    return {
        "date": result.date,
        "error": f"{where}{failure.ename}: {evalue}",
        "wall_s": round(result.wall_s, 1),
        "profile": result.profile,
        "parameters": result.parameters,
    }


def update_index(dataset_dir, dataset, result):
    """Merge the row of ``result`` into ``dataset_dir/index.json`` and rewrite ``index.html``."""
    index = load_index(dataset_dir)
    index["dataset"] = dataset
    rows = index.setdefault("notebooks", {})
    rows[result.name] = index_row(result, rows.get(result.name))
    index["notebooks"] = dict(sorted(rows.items()))
    _write_index(dataset_dir, index)
    return index


def _write_index(dataset_dir, index):
    index["updated"] = now_utc()
    atomic.write_text(Path(dataset_dir) / "index.json", json.dumps(index, indent=1) + "\n")
    headline, links = front_matter(dataset_dir)
    atomic.write_text(Path(dataset_dir) / "index.html",
                      render_index(index, further_reports(dataset_dir), dataset_dir, headline, links))


def front_matter(dataset_dir) -> tuple[str, list]:
    """The index's headline (:func:`front_door.headline` of what the folder holds) and its links:
    the README and the detailed results (relative to the repository the ``reports`` folder is
    in), the data set's front page from a sweep's index, and the other splits of the same data
    set from a data set's."""
    import os

    from motion_transition.study.front_door import headline

    root = Path(dataset_dir)
    here = root.resolve()
    reports_root = next((p for p in (here, *here.parents) if p.name == "reports"), None)
    links = []
    if reports_root is not None:
        repository = reports_root.parent
        links += [("README", os.path.relpath(repository / "README.md", here)),
                  ("detailed results", os.path.relpath(repository / "docs" / "results.md", here))]
        if here.parent != reports_root and (here.parent.parent / "index.html").is_file():
            links.append(("the study's reports", os.path.relpath(here.parent.parent / "index.html", here)))
    if reports_root is None or here.parent == reports_root:
        for other in sorted(root.parent.glob("*/index.html")):
            name = other.parent.name
            if name != root.name and (name.startswith(root.name + "-") or root.name.startswith(name + "-")):
                links.append((f"{name} reports", f"../{name}/index.html"))
    return headline(root.name, root.parent, strict=False), links


def add_to_index(dataset_dir, rows: dict):
    """Enter ``rows`` (``{name: row}``, as another run's index holds them) in
    ``dataset_dir/index.json``, replacing rows of the same names, and rewrite ``index.html``."""
    index = load_index(dataset_dir)
    index.setdefault("notebooks", {}).update(rows)
    index["notebooks"] = dict(sorted(index["notebooks"].items()))
    _write_index(dataset_dir, index)


def drop_from_index(dataset_dir, names):
    """Remove the rows of ``names`` from ``dataset_dir/index.json`` and rewrite ``index.html``
    (the reports themselves are the caller's to delete). Returns the names that had a row."""
    index = load_index(dataset_dir)
    rows = index.get("notebooks", {})
    dropped = [name for name in names if rows.pop(name, None) is not None]
    if dropped:
        _write_index(dataset_dir, index)
    return dropped


def further_reports(dataset_dir):
    """The reports below a data set's own notebooks, relative to ``dataset_dir``: each ablation
    sweep's index (``ablations/<sweep>/index.html``) and each experiment's pages
    (``experiments/<name>/<notebook>.html``), sorted."""
    root = Path(dataset_dir)
    pages = [*root.glob("ablations/*/index.html"), *root.glob("experiments/*/*.html")]
    return sorted(page.relative_to(root).as_posix() for page in pages)


_INDEX_STYLE = """
body { font-family: sans-serif; margin: 2em; max-width: 72em; line-height: 1.4; }
table { border-collapse: collapse; margin: 0.5em 0; }
th, td { border: 1px solid #d0d7de; padding: 0.3em 0.6em; text-align: left; vertical-align: top; }
th { background: #f6f8fa; }
code { font-size: 0.85em; white-space: pre-wrap; }
nav a { margin-right: 1.2em; }
.ok { color: #1a7f37; } .failed { color: #cf222e; }
.status { font-size: 0.85em; color: #57606a; }
details.last-failure { font-size: 0.8em; color: #57606a; margin-top: 0.3em; }
"""


def _last_failure_note(failure):
    """The discreet note of a row's ``last_failure``: folded, its error and parameters inside."""
    esc = html.escape
    parameters = esc(json.dumps(failure.get("parameters", {}), sort_keys=True))
    return (f'<details class="last-failure"><summary>last run failed, {esc(failure.get("date", ""))}</summary>'
            f'{esc(failure.get("error", ""))}<br><code>{parameters}</code></details>')


def training_seconds(data_dir) -> float | None:
    """The training time a report's summary records (:func:`provenance.training_record`), or
    None for a report that trains nothing or whose summary cannot be read."""
    from motion_transition.study.provenance import training_record

    path = Path(data_dir) / "summary.json"
    try:
        record = training_record(json.loads(path.read_text(encoding="utf-8")))
    except (OSError, ValueError, KeyError, TypeError, AttributeError):
        return None
    return record.get("training_seconds")


def _minutes(seconds) -> str:
    return "" if seconds is None else (f"{seconds / 60:.0f} min" if seconds >= 60 else f"{seconds:.0f} s")


def _status_cells(name, row, dataset_dir):
    """The cells of one notebook's row in the run-status table, escaped."""
    esc = html.escape
    status = f'<span class="{esc(row["status"])}">{esc(row["status"])}</span>'
    if row.get("error"):  # a row of the older layout, where a failure replaced the row
        status += f"<br>{esc(row['error'])}"
    if row.get("last_ok"):
        status += f"<br>report shown: last ok run, {esc(row['last_ok'])}"
    if row.get("last_failure"):
        status += _last_failure_note(row["last_failure"])
    data = f'<a href="{esc(row["data_dir"])}">{esc(row["data_dir"])}</a>' if row.get("data_dir") else ""
    parameters = ""
    if "parameters" in row:
        cells = "".join(f"<tr><td><code>{esc(k)}</code></td><td><code>{esc(json.dumps(v, sort_keys=True))}</code></td></tr>"
                        for k, v in sorted(row["parameters"].items()))
        parameters = f"<details><summary>{len(row['parameters'])}</summary><table>{cells}</table></details>"
    trained = training_seconds(Path(dataset_dir) / row["data_dir"]) if row.get("data_dir") and dataset_dir else None
    return [esc(name), status, _minutes(trained), f"{row['wall_s']:.0f} s" if "wall_s" in row else "",
            esc(row.get("date", "")), esc(row.get("profile", "")), parameters, data]


def _markdown_html(text: str) -> str:
    import mistune

    return mistune.create_markdown(plugins=["table"], escape=False)(text)


def _report_title(page: Path) -> str:
    """The first heading of a report (what it is about), for a report rendered before cards."""
    try:
        with open(page, encoding="utf-8") as handle:
            head = handle.read(400_000)
    except OSError:
        return ""
    found = re.search(r"<h1[^>]*>(.*?)</h1>", head, re.S)
    return html.unescape(re.sub(r"<[^>]+>", "", found.group(1))).replace("¶", "").strip() if found else ""


def _report_rows(index, dataset_dir):
    """One row per report: its link, its card's question and answer, its training time."""
    esc = html.escape
    rows = []
    for name, row in index.get("notebooks", {}).items():
        link = f'<a href="{esc(row["html"])}">{esc(name)}</a>' if row.get("html") else esc(name)
        entry = read_card(Path(dataset_dir) / row["data_dir"]) if row.get("data_dir") and dataset_dir else None
        answer = (f'<span class="status">{esc(entry["question"])}</span><br>{esc(entry["answer"])}' if entry
                  else esc(_report_title(Path(dataset_dir) / row["html"]) if row.get("html") and dataset_dir else ""))
        trained = training_seconds(Path(dataset_dir) / row["data_dir"]) if row.get("data_dir") and dataset_dir else None
        rows.append(f"<tr><td>{link}</td><td>{answer}</td><td>{_minutes(trained)}</td></tr>")
    return rows


def render_index(index, further=(), dataset_dir=None, headline: str = "", links=()):
    """The front page of a data set's reports: ``headline`` (Markdown: the study's figures),
    ``links`` (``[(text, href)]``: the README, the results, the held-out split), one row per
    report with its card's answer and training time, ``further`` (relative paths of the
    sweeps' and experiments' reports, each with its card where it has one), and the run status
    at the bottom (execution time apart from training time)."""
    esc = html.escape
    title = f"Study reports: {esc(index.get('dataset', ''))}"
    nav = "<nav>" + "".join(f'<a href="{esc(href)}">{esc(text)}</a>' for text, href in links) + "</nav>" if links else ""
    top = f"<h2>Results</h2>\n{_markdown_html(headline)}\n" if headline else ""
    reports = ("<h2>Reports</h2>\n<table><tr><th>report</th><th>what it found</th><th>training</th></tr>\n"
               + "\n".join(_report_rows(index, dataset_dir)) + "\n</table>\n")
    more = ""
    if further:
        items = []
        for link in further:
            entry = read_card(Path(dataset_dir) / link.replace(".html", "_data")) if dataset_dir else None
            note = f" — {esc(entry['answer'])}" if entry else ""
            items.append(f'<li><a href="{esc(link)}">{esc(link)}</a>{note}</li>')
        more = "<h2>Ablation sweeps and experiments</h2>\n<ul>\n" + "\n".join(items) + "\n</ul>\n"
    columns = ("notebook", "status", "training", "executed in", "date", "profile", "parameters", "data")
    header = "".join(f"<th>{column}</th>" for column in columns)
    status_rows = "\n".join("<tr>" + "".join(f"<td>{cell}</td>" for cell in _status_cells(name, row, dataset_dir))
                             + "</tr>" for name, row in index.get("notebooks", {}).items())
    status = (f'<h2>Run status</h2>\n<p class="status">Updated {esc(index.get("updated", ""))}. "Training" is the '
              f'model\'s training time as its summary records it; "executed in" the notebook\'s run.</p>\n'
              f'<table class="status"><tr>{header}</tr>\n{status_rows}\n</table>\n')
    return (f"<!DOCTYPE html>\n<html><head><meta charset=\"utf-8\"><title>{title}</title>"
            f"<style>{_INDEX_STYLE}</style></head>\n<body><h1>{title}</h1>\n{nav}\n{top}{reports}{more}{status}"
            f"</body></html>\n")
