"""Publishing a run: the executed notebook as one HTML report with a header cell (revision,
profile, parameters, time), and the report index (``index.json`` and ``index.html``) of a
dataset's folder, merged with the rows earlier runs left."""

import copy
import datetime
import html
import json
from pathlib import Path

import nbformat
from nbconvert import HTMLExporter

from motion_transition import __version__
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


def _with_header(nb, header):
    """A copy of ``nb`` with ``header`` after its title cell (or first, without a title)."""
    nb = copy.deepcopy(nb)
    cells = nb.cells
    has_title = cells and cells[0].cell_type == "markdown" and cells[0].source.lstrip().startswith("#")
    cells.insert(1 if has_title else 0, header)
    return nb


def render_html(nb, title):
    """The HTML page of an executed notebook as a report: prose, tables and figures, the code
    left out (it is the notebook's, ``notebooks/<name>.py``), no prompts, images embedded."""
    exporter = HTMLExporter(exclude_input=True, exclude_input_prompt=True, exclude_output_prompt=True,
                            embed_images=True)
    body, _ = exporter.from_notebook_node(nb, resources={"metadata": {"name": title}})
    return body


def publish(nb, result, dataset_dir, revision, executed_dir):
    """Write the HTML page of an executed notebook into ``dataset_dir`` (the report a reader
    opens, the one form the repository keeps) and the executed notebook itself into
    ``executed_dir`` (``build/executed/<dataset>/``: for opening in Jupyter; not committed,
    since with its embedded animations it doubles the size of every report)."""
    ipynb = Path(executed_dir) / f"{result.name}.ipynb"
    page = dataset_dir / f"{result.name}.html"
    atomic.write_text(ipynb, nbformat.writes(nb))
    atomic.write_text(page, render_html(_with_header(nb, _header_cell(result, revision)), result.name))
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
    atomic.write_text(Path(dataset_dir) / "index.html", render_index(index, further_reports(dataset_dir)))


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
body { font-family: sans-serif; margin: 2em; }
table { border-collapse: collapse; }
th, td { border: 1px solid #ccc; padding: 0.3em 0.6em; text-align: left; vertical-align: top; }
code { font-size: 0.85em; white-space: pre-wrap; }
.ok { color: #1a7f37; } .failed { color: #cf222e; }
details.last-failure { font-size: 0.8em; color: #57606a; margin-top: 0.3em; }
"""


def _last_failure_note(failure):
    """The discreet note of a row's ``last_failure``: folded, its error and parameters inside."""
    esc = html.escape
    parameters = esc(json.dumps(failure.get("parameters", {}), sort_keys=True))
    return (f'<details class="last-failure"><summary>last run failed, {esc(failure.get("date", ""))}</summary>'
            f'{esc(failure.get("error", ""))}<br><code>{parameters}</code></details>')


def _index_cells(name, row):
    """The table cells of one notebook's row, escaped."""
    esc = html.escape
    link = f'<a href="{esc(row["html"])}">{esc(name)}</a>' if row.get("html") else esc(name)
    status = f'<span class="{esc(row["status"])}">{esc(row["status"])}</span>'
    if row.get("error"):  # a row of the older layout, where a failure replaced the row
        status += f"<br>{esc(row['error'])}"
    if row.get("last_ok"):
        status += f"<br>report shown: last ok run, {esc(row['last_ok'])}"
    if row.get("last_failure"):
        status += _last_failure_note(row["last_failure"])
    data = f'<a href="{esc(row["data_dir"])}">{esc(row["data_dir"])}</a>' if row.get("data_dir") else ""
    parameters = f'<code>{esc(json.dumps(row["parameters"], sort_keys=True))}</code>' if "parameters" in row else ""
    return [
        link,
        status,
        f"{row['wall_s']:.1f} s" if "wall_s" in row else "",
        esc(row.get("date", "")),
        esc(row.get("profile", "")),
        parameters,
        data,
    ]


def render_index(index, further=()):
    """The HTML page of an index; ``further``: links (relative paths) to the sweeps' and
    experiments' reports below it."""
    title = f"Study reports: {html.escape(index.get('dataset', ''))}"
    columns = ("Notebook", "Status", "Wall time", "Date", "Profile", "Parameters", "Data")
    header = "".join(f"<th>{column}</th>" for column in columns)
    rows = "\n".join(
        "<tr>" + "".join(f"<td>{cell}</td>" for cell in _index_cells(name, row)) + "</tr>"
        for name, row in index.get("notebooks", {}).items()
    )
    more = ""
    if further:
        items = "\n".join(f'<li><a href="{html.escape(link)}">{html.escape(link)}</a></li>' for link in further)
        more = f"<h2>Ablation sweeps and experiments</h2>\n<ul>\n{items}\n</ul>\n"
    return (
        f"<!DOCTYPE html>\n<html><head><meta charset=\"utf-8\"><title>{title}</title>"
        f"<style>{_INDEX_STYLE}</style></head>\n<body><h1>{title}</h1>\n"
        f"<p>Updated {html.escape(index.get('updated', ''))}.</p>\n"
        f"<table><tr>{header}</tr>\n{rows}\n</table>\n{more}</body></html>\n"
    )


