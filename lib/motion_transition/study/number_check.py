"""The numbers a prose document states, checked against the committed files it cites.

A passage of Markdown between ``<!-- numbers: PATH [PATH ...] -->`` and ``<!-- /numbers -->``
states figures taken from those files (paths from the repository root: CSV, JSON, or any text).
:func:`unmatched` lists each number of the passage's prose (code spans, links and dates left
out) that no value of the files gives at the precision printed: ``3.85`` is matched by any
value that rounds to it at two decimals, ``2,000`` by 2000, ``0.67 %`` by 0.67 or by 0.0067
(a fraction), ``39.6 min`` by 39.6 or by 2,376 (seconds, as the runs record time), a number
with no sign by a negative value as well (prose says "less" where a file
holds a negative difference). Numbers inside the files' strings count too (a card's budget
sentence, a condition such as ``0.667x``). It is a check that each figure is in the data, not
that it is the right one of them: a small integer is in almost any file, a four-digit figure
seldom by chance, and a file of more than :data:`MAX_DISTINCT` distinct numbers (a loss log)
cannot be cited, since it would hold nearly any figure."""

from __future__ import annotations

import csv
import json
import math
import re
from pathlib import Path

BLOCK = re.compile(r"<!-- numbers: (?P<paths>[^>]*?) -->(?P<body>.*?)<!-- /numbers -->", re.S)
# A number as prose writes it: an optional sign, digits with thousands commas, decimals, and an
# optional per cent sign; not a part of a word, a version or a date.
NUMBER = re.compile(r"(?<![\w.\-/])(?P<sign>[+\-−]?)(?P<digits>\d{1,3}(?:,\d{3})+|\d+)(?P<decimals>\.\d+)?"
                    r"(?P<percent>\s?%)?(?P<minutes>\s?min\b)?(?![\w\-/]|\.\d)")
_CODE = re.compile(r"`[^`]*`")
_LINK_TARGET = re.compile(r"\]\([^)]*\)")
_DATE = re.compile(r"\b\d{4}-\d{2}-\d{2}\b")
# A file of more distinct numbers than this (a loss log, a per-frame table) would match almost any
# figure at two decimals: it cannot be cited.
MAX_DISTINCT = 1500
_NUMBER_IN_TEXT = re.compile(r"[+\-]?\d+(?:,\d{3})*(?:\.\d+)?(?:[eE][+\-]?\d+)?")


def blocks(text: str) -> list[tuple[list[str], str]]:
    """``(cited paths, passage)`` of every numbers block of ``text``."""
    return [(match["paths"].split(), match["body"]) for match in BLOCK.finditer(text)]


def prose_numbers(passage: str) -> list[str]:
    """The numbers of a passage's prose as printed (code spans, link targets, dates, HTML
    comments and notebook numbers such as ``04`` left out)."""
    prose = re.sub(r"<!--.*?-->", " ", passage, flags=re.S)
    for pattern in (_CODE, _LINK_TARGET, _DATE):
        prose = pattern.sub(" ", prose)
    # "04", "07": a notebook's number, not a figure
    return [match.group(0).strip() for match in NUMBER.finditer(prose)
            if not (match["digits"].startswith("0") and len(match["digits"]) > 1)]


def _numbers_of_text(text: str) -> list[float]:
    out = []
    for token in _NUMBER_IN_TEXT.findall(text):
        try:
            out.append(float(token.replace(",", "")))
        except ValueError:
            pass
    return out


def _walk(value, out: list[float]) -> None:
    if isinstance(value, bool) or value is None:
        return
    if isinstance(value, (int, float)):
        if math.isfinite(value):
            out.append(float(value))
    elif isinstance(value, str):
        out.extend(_numbers_of_text(value))
    elif isinstance(value, dict):
        for key, item in value.items():
            out.extend(_numbers_of_text(str(key)))
            _walk(item, out)
    elif isinstance(value, (list, tuple)):
        for item in value:
            _walk(item, out)


def file_values(path: Path) -> list[float]:
    """Every number a committed file holds: JSON values (and the numbers inside its strings and
    keys), CSV cells, or the numbers of any other text."""
    text = Path(path).read_text(encoding="utf-8")
    out: list[float] = []
    if Path(path).suffix == ".json":
        _walk(json.loads(text), out)
    elif Path(path).suffix == ".csv":
        for row in csv.reader(text.splitlines()):
            for cell in row:
                out.extend(_numbers_of_text(cell))
    else:
        out.extend(_numbers_of_text(text))
    return out


def matches(printed: str, values) -> bool:
    """Whether some value rounds to ``printed`` at its printed precision (see the module)."""
    match = NUMBER.fullmatch(printed.strip())
    if match is None:
        raise ValueError(f"{printed!r} is not a number as prose prints it")
    decimals = len(match["decimals"]) - 1 if match["decimals"] else 0
    number = float(match["digits"].replace(",", "") + (match["decimals"] or ""))
    signed = -number if match["sign"] in ("-", "−") else number
    half = 0.5 * 10 ** -decimals + 1e-9 * max(1.0, abs(number))
    candidates = []
    for v in values:
        candidates.append(v)
        if match["percent"]:
            candidates.append(100 * v)
        if match["minutes"]:
            candidates.append(v / 60)
    for v in candidates:
        if abs(v - signed) <= half or (not match["sign"] and abs(abs(v) - number) <= half):
            return True
    return False


def unmatched(text: str, root: Path) -> list[str]:
    """``"<number> (cited: <paths>)"`` for each number of each numbers block of ``text`` that its
    cited files do not give; a cited file that is missing is listed as such."""
    problems = []
    for paths, passage in blocks(text):
        values: list[float] = []
        for path in paths:
            source = Path(root) / path
            if not source.is_file():
                problems.append(f"{path}: cited, but not a committed file")
                continue
            held = file_values(source)
            if len(set(held)) > MAX_DISTINCT:
                problems.append(f"{path}: holds {len(set(held)):,} distinct numbers, too many to check a figure "
                                f"against (at most {MAX_DISTINCT:,}): cite the smaller file it was summarised in")
                continue
            values.extend(held)
        for printed in prose_numbers(passage):
            if not matches(printed, values):
                problems.append(f"{printed} (cited: {', '.join(paths)})")
    return problems
