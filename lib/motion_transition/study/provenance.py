"""Where every committed report came from, in one place: for each report of ``reports/`` (the
studies' notebooks, every sweep variant, every experiment), the date it was made, the code's
revision, the processor and threads its model trained on, its training time and iterations,
and, for a variant, the twin it was copied from. Read from the files the reports committed
(their ``index.json`` rows, their data folders' ``summary.json`` and ``sweep_done.json``, and the
revision a report's header states where its row predates the field), so the README and the
results document need not carry commits and machines. ``docs/provenance.md`` is this module's
output (``python -m motion_transition.study.provenance``), kept equal to it by a test.
"""

from __future__ import annotations

import json
import re
from pathlib import Path

import pandas as pd

from motion_transition.util import atomic

COLUMNS = ("report", "made", "revision", "trained on", "threads", "training (min)", "iterations", "copied from")
_HEADER_REVISION = re.compile(r"revision <code>([0-9a-f]{7,40}(?:-dirty)?)</code>")
DOC = Path("docs/provenance.md")


def _json(path: Path) -> dict:
    if not path.is_file():
        return {}
    try:
        return json.loads(path.read_text(encoding="utf-8"))
    except ValueError as error:
        raise ValueError(f"{path}: not a readable JSON file ({error})") from None


def training_record(summary: dict) -> dict:
    """What a report's summary says of the training it reports: the processor and threads, the
    seconds and iterations; notebook 02 (and a sweep variant) keeps them under ``schedule``,
    notebook 01 under ``iterations`` and ``hardware``; {} for a report that trains nothing."""
    if "schedule" in summary and "training_seconds" in summary["schedule"]:
        schedule = summary["schedule"]
        hardware, seconds, steps = schedule.get("hardware", {}), schedule["training_seconds"], schedule.get("iterations_done")
    elif "iterations" in summary and isinstance(summary["iterations"], dict) and "elapsed_seconds" in summary["iterations"]:
        hardware, seconds, steps = summary.get("hardware", {}), summary["iterations"]["elapsed_seconds"], \
            summary["iterations"].get("steps_done")
    else:
        return {}
    return {"trained on": hardware.get("processor", ""), "threads": hardware.get("torch_threads", ""),
            "training_seconds": float(seconds), "iterations": steps}


def _trained(summary: dict) -> dict:
    record = training_record(summary)
    if record:
        record["training (min)"] = round(record.pop("training_seconds") / 60.0, 1)
    return record


def _header_revision(page: Path) -> str:
    if not page.is_file():
        return ""
    found = _HEADER_REVISION.search(page.read_text(encoding="utf-8", errors="replace"))
    return found.group(1) if found else ""


def _rows_of_index(folder: Path, root: Path) -> list[dict]:
    index = _json(folder / "index.json")
    rows = []
    for name, row in index.get("notebooks", {}).items():
        if row.get("status") != "ok":
            continue
        page, data = folder / row.get("html", f"{name}.html"), folder / row.get("data_dir", f"{name}_data/")
        marker = _json(data / "sweep_done.json")
        rows.append({"report": page.relative_to(root).as_posix(), "made": row.get("date", "")[:10],
                     "revision": row.get("revision") or _header_revision(page),
                     **_trained(_json(data / "summary.json")), "copied from": marker.get("copied_from", "")})
    return rows


UNCOMMITTED = "synthetic"


def provenance_rows(reports_dir="reports") -> pd.DataFrame:
    """One row per committed report under ``reports_dir`` (:data:`COLUMNS`), in the order of
    the folders: each study's notebooks, its sweeps' variants, its experiments."""
    root = Path(reports_dir)
    rows = []
    # The tiny study's reports (reports/synthetic/) are rendered by every `make study` and never
    # committed (.gitignore): they have no provenance to record.
    for study in sorted(p for p in root.iterdir() if (p / "index.json").is_file() and p.name != UNCOMMITTED):
        rows += _rows_of_index(study, root.parent)
        for sweep in sorted(p for p in (study / "ablations").glob("*") if (p / "index.json").is_file()):
            rows += _rows_of_index(sweep, root.parent)
        for data in sorted(study.glob("experiments/*/*_data")):
            page = data.parent / (data.name[: -len("_data")] + ".html")
            if page.is_file():
                rows.append({"report": page.relative_to(root.parent).as_posix(), "made": "",
                             "revision": _header_revision(page), **_trained(_json(data / "summary.json")),
                             "copied from": ""})
    return pd.DataFrame([{c: row.get(c, "") for c in COLUMNS} for row in rows], columns=list(COLUMNS), dtype=object)


def render(table: pd.DataFrame) -> str:
    """``docs/provenance.md`` from :func:`provenance_rows`: a table per reports folder."""
    lines = ["# Provenance of the committed reports", "",
             "Generated by `python -m motion_transition.study.provenance` from the files each report committed "
             "(its index row, its `summary.json` and `sweep_done.json`); `tests/test_provenance.py` keeps it "
             "equal to them. *made*: the date the report was rendered; *revision*: the code it was rendered "
             "at (`-dirty`: with uncommitted changes to code outside `reports/`; empty: not recorded); "
             "*trained on*: the processor and threads the model trained on, *training*: its training time "
             "(for a report drawn again from a release, the original run's); *copied from*: the run a "
             "variant shares with another sweep.", ""]
    folders = table["report"].map(_folder)
    for folder, part in table.groupby(folders, sort=False):
        lines += [f"## `{folder}/`", "", "| " + " | ".join(COLUMNS) + " |", "|" + "---|" * len(COLUMNS)]
        for _, row in part.iterrows():
            cells = [row["report"][len(folder) + 1:]] + [_cell(row[c]) for c in COLUMNS[1:]]
            lines.append("| " + " | ".join(cells) + " |")
        lines.append("")
    return "\n".join(lines)


def _folder(report: str) -> str:
    """The table a report is listed in: its folder, the experiments of a study all in one."""
    head, _, _ = report.partition("/experiments/")
    return f"{head}/experiments" if "/experiments/" in report else report.rsplit("/", 1)[0]


def _cell(value) -> str:
    if value == "" or value is None:
        return ""
    if isinstance(value, float):
        return f"{value:,.1f}"
    if isinstance(value, int):
        return f"{value:,}"
    return str(value)


def main(argv=None) -> int:
    import argparse

    parser = argparse.ArgumentParser(prog="python -m motion_transition.study.provenance",
                                     description="Write docs/provenance.md from the committed reports.")
    parser.add_argument("--reports-dir", default="reports")
    parser.add_argument("--output", default=str(DOC))
    args = parser.parse_args(argv)
    if not Path(args.reports_dir).is_dir():
        parser.error(f"{args.reports_dir}: no such reports folder")
    table = provenance_rows(args.reports_dir)
    atomic.write_text(Path(args.output), render(table))
    print(f"{args.output}: {len(table)} reports")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
