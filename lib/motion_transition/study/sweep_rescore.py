"""A finished sweep variant scored again, by content group, from the weights it was evaluated
with: for variants that trained before notebook 02 split its benchmark by content
(``summary["benchmark_by_content"]``). Issue 35's fixes for standing feet are judged on the
standing windows, and the method's seeds they are judged against trained before that split.

The weights are the run folder's ``inference.pt`` (the file 02 scored); the benchmark over all
windows is computed again beside the split and must equal the variant's committed figures, or
nothing is written: the same weights on the same windows give the same numbers, so a mismatch
means another file or other windows. What passes is written, whole, to
``<variant>_data/by_content.json`` (:data:`~motion_transition.study.sweeps.BY_CONTENT_FILE`),
which :func:`motion_transition.study.sweep_results.collect_sweep` reads as if 02 had written it.
"""

from __future__ import annotations

import json
import math
from datetime import datetime, timezone

from motion_transition.study.sweeps import BY_CONTENT_FILE, DONE_MARKER, read_json, sweep_dir, under_root
from motion_transition.util import atomic

# 02's parameters that choose the windows, with 02's defaults (its parameters cell).
_DATA_DEFAULTS = {"cache_dir": "build/cache", "bvh_split": "every:10", "skeleton_map": "", "split": "standard"}
# The committed figures and the ones scored again agree to this relative difference: the same
# float64 scoring of the same frames; the generator's float32 arithmetic may order differently
# under another thread count.
AGREEMENT = 1e-5


class RescoreProblem(ValueError):
    """A variant that cannot be scored again: what is missing or does not agree, in one line."""


def _differences(committed: dict, scored: dict) -> list[str]:
    """The figures (``method metric length``) where ``scored`` differs from ``committed``."""
    wrong = []
    for method, per_metric in committed.items():
        if not isinstance(per_metric, dict):
            continue
        for metric, values in per_metric.items():
            for n, value in values.items():
                again = scored.get(method, {}).get(metric, {}).get(n)
                if again is None or not math.isclose(again, value, rel_tol=AGREEMENT, abs_tol=1e-9):
                    wrong.append(f"{method} {metric}@{n}: committed {value:.6g}, scored again {again}")
    return wrong


def rescore_variant(sweep: str, name: str, dataset: str, reports_dir="reports", data_path=None,
                    threads: int = 1, cache: dict | None = None) -> dict:
    """Score the finished variant ``name`` of ``sweep`` by content group and write its
    ``by_content.json``; returns what was written. Raises :class:`RescoreProblem` (and writes
    nothing) when the variant is not finished, its weights are gone, or the figures over all
    windows differ from its committed ones. ``cache``: a dict kept between calls, holding the
    benchmark windows of each data set and split read so far."""
    from motion_transition.data.datasets import load_motion_data, select_split
    from motion_transition.data.generic_bvh import options_for
    from motion_transition.evaluation import benchmark
    from motion_transition.study.runner import REPO_ROOT, git_revision

    data_dir = sweep_dir(sweep, dataset, reports_dir) / f"{name}_data"
    marker, summary = read_json(data_dir / DONE_MARKER), read_json(data_dir / "summary.json")
    if not marker or not summary or "benchmark" not in summary:
        raise RescoreProblem(f"{sweep}/{name}: not a finished, evaluated variant in {data_dir}")
    if "benchmark_by_content" in summary:
        raise RescoreProblem(f"{sweep}/{name}: its summary already holds the benchmark by content")
    weights = under_root(marker.get("trained_in") or marker["parameters"]["run_dir"]) / "inference.pt"
    if not weights.is_file():
        raise RescoreProblem(f"{sweep}/{name}: its weights {weights} are gone (the run folder was removed): "
                             f"only training it again can score it by content")
    parameters = {**_DATA_DEFAULTS, **marker["parameters"]}
    source = data_path or parameters["data_path"]
    key = (parameters["dataset"], str(source), parameters["split"], parameters["bvh_split"], parameters["skeleton_map"])
    cache = {} if cache is None else cache
    if key not in cache:
        options = options_for(parameters["dataset"], parameters["skeleton_map"], parameters["bvh_split"])
        data = select_split(load_motion_data(parameters["dataset"], source, cache_dir=parameters["cache_dir"],
                                             options=options), parameters["split"])
        cache[key] = benchmark.load_benchmark(data)
    bench = cache[key]
    lengths = sorted(int(n) for n in summary["benchmark"]["model"]["L2P"])
    methods = {"interp": benchmark.BASELINES["interp"],
               "model": benchmark.benchmark_method(weights, threads=threads)}
    results = benchmark.evaluate(bench, methods, lengths, by_content=True)
    wrong = _differences(summary["benchmark"], results)
    if wrong:
        raise RescoreProblem(f"{sweep}/{name}: scored again from {weights}, the benchmark over all windows differs "
                             f"from the committed one ({len(wrong)} figures; first: {wrong[0]}): not written")
    record = {"benchmark_by_content": results["by_content"],
              "scored_from": {"weights": str(marker.get("trained_in")) + "/inference.pt",
                              "sha256": atomic.file_sha256(weights), "revision": git_revision(REPO_ROOT),
                              "date": datetime.now(timezone.utc).isoformat(timespec="seconds"),
                              "agrees_with_summary_within": AGREEMENT}}
    atomic.write_text(data_dir / BY_CONTENT_FILE, json.dumps(record, indent=1) + "\n")
    return record


def rescore_sweep(sweep: str, dataset: str, reports_dir="reports", names=None, data_path=None, threads: int = 1,
                  log=print) -> dict:
    """:func:`rescore_variant` for every finished variant of ``sweep`` (or ``names``) without
    figures by content yet; ``{name: "scored" | the problem}``."""
    target = sweep_dir(sweep, dataset, reports_dir)
    if names is None:
        names = sorted(d.name[: -len("_data")] for d in target.glob("*_data") if (d / DONE_MARKER).is_file())
    outcome, cache = {}, {}
    for name in names:
        if (target / f"{name}_data" / BY_CONTENT_FILE).is_file():
            outcome[name] = "already scored"
            continue
        try:
            rescore_variant(sweep, name, dataset, reports_dir, data_path, threads, cache)
            outcome[name] = "scored"
        except RescoreProblem as problem:
            outcome[name] = str(problem)
        log(f"{sweep}/{name}: {outcome[name]}")
    return outcome
