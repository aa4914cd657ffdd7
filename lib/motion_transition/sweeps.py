"""Ablation sweeps of the sampler's two schedules: ``z_target`` and ``z_dt``.

The paper ablates neither the scheduled target noise ``z_target`` nor the time-to-arrival
embedding ``z_dt`` (spec sections 3 and 5); this study does. A sweep is a list of
:class:`Variant` objects, each a set of parameters for the sampler training notebook
``notebooks/02_sampler.py``; one variant is one papermill execution of that notebook, run
through the study runner's own :func:`motion_transition.study.run_notebook`, so that it is
converted, executed, checked for failures and published exactly as a study notebook is.

For a sweep ``S``, data set ``D`` and variant ``V``:

* training run (checkpoints, log): ``build/runs/D/ablations/S/V/``;
* report: ``reports/D/ablations/S/V.html``, with an ``index.html`` of the sweep (the executed
  notebook stays in the runner's scratch, ``executed/``);
* data behind it (``summary.json``, ``losses.csv``, ...): ``reports/D/ablations/S/V_data/``,
  plus the done-marker ``sweep_done.json`` holding the parameters it ran with;
* the runner's scratch (converted, executed and failed notebooks): ``build/ablations/D/S/``.

A variant whose ``summary.json`` and done-marker exist, with the same parameters, the same
manifold checkpoint (its SHA-256 is recorded) and a finished training run, is reused and not
run again; one that another sweep of the data set has finished with exactly the same
configuration (``paper-s0`` is in both sweeps) is copied from it. Otherwise it is (re)run: the notebook
resumes its training from ``run_dir/checkpoint.pt`` when the checkpoint was made with the
same training parameters (an interrupted sweep, a run stopped by ``max_minutes``, or a larger
``iterations``), and starts afresh when they differ (the run folder is then emptied: a
checkpoint of another configuration must not be resumed). ``sweep_run.json`` in the run
folder records what the checkpoint was trained with.

Cost of one variant (see :data:`SWEEP_PROFILES`):

* ``tiny`` (synthetic data, 10 iterations of batch 4, benchmark and robustness checks on the
  small synthetic test split): about 40-60 s of wall time on one CPU core, most of it kernel
  start-up, evaluation and the HTML export (measured: see the sweep's ``index.html``);
* ``full`` (Bandai-Namco-2, 500 iterations of batch 32 capped at 30 minutes): about 25-30
  minutes of training on 2 CPU cores (the sampler profile of notebook 02 budgets 1,500 such
  iterations in 75 minutes) plus a few minutes of evaluation, so about 5-6 h for the 11
  ``z_target`` variants and 3-4 h for the 7 ``z_dt`` variants. A variant stopped by the
  30-minute cap is resumed by the next call of the sweep.

Command line::

    python -m motion_transition.sweeps --sweep z_target|z_dt --profile tiny|full
        [--dataset NAME] [--data PATH] [--only v1,v2 | --all] [-p key=value ...]
        [--reports-dir reports] [--build-dir build] [--force] [--list]
"""

from __future__ import annotations

import argparse
import ast
import copy
import hashlib
import json
import os
import re
import shutil
import sys
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
import pandas as pd

from . import atomic, repository, study
from .model import SamplerConfig
from .profiles import DATA_PATHS, expand_paths

SAMPLER_NOTEBOOK = "02_sampler"
DONE_MARKER = "sweep_done.json"
RUN_MARKER = "sweep_run.json"

# 02_sampler parameters that do not change the trained weights. A change of any other one
# means that a checkpoint in the run folder belongs to another configuration.
NON_TRAINING = frozenset({"output_dir", "profile", "cache_dir", "evaluate", "robustness", "release_checkpoint",
                          "n_examples", "n_samples", "max_minutes", "checkpoint_every", "iterations"})

_SEED_SUFFIX = re.compile(r"-s(\d+)$")


# --------------------------------------------------------------------------- variants


@dataclass(frozen=True)
class Variant:
    """One configuration of a sweep: a name and parameters for ``02_sampler``.

    A name ending in ``-s<k>`` is seed ``k`` of the group named by the rest (``paper-s1`` is
    seed 1 of ``paper``); its parameters then set ``seed`` to ``k``.
    """

    name: str
    parameters: dict = field(default_factory=dict)
    description: str = ""

    @property
    def group(self):
        return group_of(self.name)


def group_of(name):
    """The variant's name without its ``-s<k>`` seed suffix."""
    return _SEED_SUFFIX.sub("", name)


def _noise(target_noise=True, std=0.5, t_zero=5.0, t_period=30.0, decay=True):
    """Every z_target knob, so that a variant does not depend on the base parameters."""
    return {"target_noise": target_noise, "target_noise_std": std, "t_zero": t_zero, "t_period": t_period,
            "noise_decay": decay}


def _embedding(on=True, size=SamplerConfig.time_embedding_size, clamp=SamplerConfig.time_embedding_clamp):
    """Every z_dt knob."""
    return {"time_embedding": on, "time_embedding_size": size, "time_embedding_clamp": clamp}


PAPER_NOISE = "the paper's schedule: std 0.5, no noise within 5 frames of the target, full noise from 30"
PAPER_EMBEDDING = "the paper's sinusoid, d = 256, with dt clamped at 30 frames (the longest trained transition)"

Z_TARGET_VARIANTS = (
    Variant("paper-s0", {**_noise(), "seed": 0}, PAPER_NOISE + " (seed 0)"),
    Variant("paper-s1", {**_noise(), "seed": 1}, PAPER_NOISE + " (seed 1)"),
    Variant("none-s0", {**_noise(target_noise=False), "seed": 0}, "no target noise at all (seed 0)"),
    Variant("none-s1", {**_noise(target_noise=False), "seed": 1}, "no target noise at all (seed 1)"),
    Variant("constant", _noise(decay=False), "noise of std 0.5 at every dt, even at the target (λ = 1)"),
    Variant("t_zero=0", _noise(t_zero=0.0), "noise fades to zero only at the target itself"),
    Variant("t_zero=10", _noise(t_zero=10.0), "the last 10 frames are noise-free"),
    Variant("t_period=15", _noise(t_period=15.0), "full noise only from 15 frames away (a shorter ramp)"),
    Variant("t_period=60", _noise(t_period=60.0), "a longer ramp: never full noise inside the 5-30 training range"),
    Variant("std=0.25", _noise(std=0.25), "half the paper's noise"),
    Variant("std=1.0", _noise(std=1.0), "twice the paper's noise (std 1, which is also 'variance 1')"),
)

Z_DT_VARIANTS = (
    Variant("paper-s0", {**_embedding(), "seed": 0}, PAPER_EMBEDDING + " (seed 0)"),
    Variant("paper-s1", {**_embedding(), "seed": 1}, PAPER_EMBEDDING + " (seed 1)"),
    Variant("none", _embedding(on=False), "no time-to-arrival embedding: the sampler must infer dt itself"),
    Variant("d=64", _embedding(size=64), "d = 64: only the first 64 of the 256 encoding dims get the sinusoid"),
    Variant("d=128", _embedding(size=128), "d = 128"),
    Variant("clamp=0", _embedding(clamp=0.0), "no clamp: long transitions get embeddings never seen in training"),
    Variant("clamp=45", _embedding(clamp=45.0), "dt clamped at 45 frames, beyond the trained 30"),
)

SWEEPS = {"z_target": Z_TARGET_VARIANTS, "z_dt": Z_DT_VARIANTS}

# The budgets of a sweep: parameters of 02_sampler common to all variants ("{dataset}" is
# replaced by the data set), and the variants run by default (None: all of them).
SWEEP_PROFILES = {
    "tiny": {
        "description": "synthetic data, 10 iterations of batch 4 per variant: checks that a sweep runs (~1 min a variant)",
        "dataset": "synthetic",
        "parameters": {"manifold_checkpoint": "{build}/runs/{dataset}/manifold/checkpoint.pt", "cache_dir": "{build}/cache",
                       "iterations": 10,
                       "batch_size": 4, "durations": [5, 15, 45], "max_minutes": 0.0, "checkpoint_every": 10, "evaluate": True,
                       "robustness": True, "release_checkpoint": "", "n_examples": 1, "n_samples": 2, "seed": 0},
        "variants": {"z_target": ["paper-s0", "none-s0"], "z_dt": ["paper-s0", "none"]},
    },
    "full": {
        "description": "Bandai-Namco-2, 500 iterations of batch 32 per variant, at most 30 min each (~30 min a variant)",
        "dataset": "bandai-namco-2",
        "parameters": {"manifold_checkpoint": "checkpoints/{dataset}/manifold.pt", "cache_dir": "{build}/cache",
                       "iterations": 500,
                       "batch_size": 32, "max_minutes": 30.0, "checkpoint_every": 50, "evaluate": True,
                       "robustness": True, "release_checkpoint": "", "n_examples": 1, "n_samples": 3, "seed": 0},
        "variants": {"z_target": None, "z_dt": None},
    },
}


def get_sweep(sweep_name):
    """The variants of ``sweep_name``; a ``KeyError`` naming the known sweeps otherwise."""
    try:
        return SWEEPS[sweep_name]
    except KeyError:
        raise KeyError(f"unknown sweep {sweep_name!r}; known sweeps: {', '.join(sorted(SWEEPS))}") from None


def _sweep_profile(profile):
    try:
        return SWEEP_PROFILES[profile]
    except KeyError:
        raise KeyError(f"unknown sweep profile {profile!r}; known: {', '.join(sorted(SWEEP_PROFILES))}") from None


def select_variants(sweep_name, names=None, profile=None):
    """The variants of a sweep named in ``names`` (in the sweep's order), or by default the
    profile's default list (all variants without a profile, or for a profile listing None)."""
    variants = get_sweep(sweep_name)
    if not names and profile is not None:
        names = _sweep_profile(profile)["variants"].get(sweep_name)
    if not names:
        return list(variants)
    known = {variant.name for variant in variants}
    unknown = [name for name in names if name not in known]
    if unknown:
        raise ValueError(f"sweep {sweep_name} has no variant {', '.join(map(repr, unknown))}; "
                         f"known: {', '.join(v.name for v in variants)}")
    return [variant for variant in variants if variant.name in set(names)]


def base_parameters(profile, dataset=None, data_path=None, overrides=None):
    """The 02_sampler parameters common to a sweep's variants under a sweep profile.

    ``dataset`` switches the data set (its default path from
    :data:`motion_transition.profiles.DATA_PATHS` unless ``data_path`` is given); values of
    ``overrides`` that are None are ignored, so that a notebook may pass its unset knobs.
    """
    spec = _sweep_profile(profile)
    dataset = dataset or spec["dataset"]
    if data_path is None:
        if dataset not in DATA_PATHS:
            raise ValueError(f"no default data_path for dataset {dataset!r}; give one")
        data_path = DATA_PATHS[dataset]
    params = {"dataset": dataset, "data_path": data_path, **copy.deepcopy(spec["parameters"])}
    params.update({k: v for k, v in (overrides or {}).items() if v is not None})
    params["profile"] = f"sweep-{profile}"
    return expand_paths(params, dataset)


# --------------------------------------------------------------------------- the notebook


def notebook_defaults(notebook_path=None):
    """The parameters the ``parameters`` cell of a percent-format notebook declares, with
    their default values (literals only; others map to None). Default: 02_sampler."""
    import jupytext

    path = Path(notebook_path or study.StudyPaths.default().notebooks_dir / f"{SAMPLER_NOTEBOOK}.py")
    nb = jupytext.read(path)
    cells = [c for c in nb.cells if "parameters" in c.get("metadata", {}).get("tags", [])]
    if not cells:
        raise ValueError(f"{path} has no cell tagged 'parameters'")
    defaults = {}
    for node in ast.parse(cells[0].source).body:
        if isinstance(node, ast.Assign):
            for target in node.targets:
                if isinstance(target, ast.Name):
                    try:
                        defaults[target.id] = ast.literal_eval(node.value)
                    except ValueError:
                        defaults[target.id] = None
    return defaults


def check_parameters(parameters, known):
    """Fail on parameters the sampler notebook does not declare (the runner would drop them)."""
    unknown = sorted(set(parameters) - set(known))
    if unknown:
        raise ValueError(f"{SAMPLER_NOTEBOOK} declares no parameter {', '.join(unknown)}")


def _canonical(obj):
    """``obj`` as JSON would give it back (tuples become lists, keys strings)."""
    return json.loads(json.dumps(obj, sort_keys=True, default=str))


def _read_json(path):
    try:
        return json.loads(Path(path).read_text(encoding="utf-8"))
    except (OSError, ValueError):
        return None


def input_fingerprint(parameters, root=None):
    """What a run reads besides its parameters: the SHA-256 of the manifold checkpoint (None
    if absent), so that a retrained manifold at the same path invalidates the variants."""
    path = parameters.get("manifold_checkpoint")
    if not path:
        return {"manifold_sha256": None}
    path = Path(path) if Path(path).is_absolute() else Path(root or study.REPO_ROOT) / path
    digest = hashlib.sha256()
    try:
        with open(path, "rb") as handle:
            for block in iter(lambda: handle.read(1 << 20), b""):
                digest.update(block)
    except OSError:
        return {"manifold_sha256": None}
    return {"manifold_sha256": digest.hexdigest()}


def is_done(data_dir, parameters, inputs=None):
    """Whether ``data_dir`` holds a finished run of exactly ``parameters`` (and ``inputs``,
    see :func:`input_fingerprint`, when given)."""
    data_dir = Path(data_dir)
    marker = _read_json(data_dir / DONE_MARKER)
    summary = _read_json(data_dir / "summary.json")
    if marker is None or summary is None:
        return False
    finished = summary.get("run", {}).get("finished", True)
    same_inputs = inputs is None or marker.get("inputs") == _canonical(inputs)
    return bool(finished) and same_inputs and marker.get("parameters") == _canonical(parameters)


def _training_identity(parameters, inputs=None):
    identity = {k: v for k, v in parameters.items() if k not in NON_TRAINING}
    return _canonical({**identity, "_inputs": inputs or {}})


def prepare_run_dir(run_dir, parameters, inputs=None):
    """Keep ``run_dir`` for resuming if its checkpoint was trained with these training
    parameters and inputs (and no more iterations than asked); empty it otherwise.
    Returns True if a checkpoint is kept to resume."""
    run_dir = Path(run_dir)
    identity = _training_identity(parameters, inputs)
    marker = _read_json(run_dir / RUN_MARKER)
    keep = (
        marker is not None
        and marker.get("identity") == identity
        and int(parameters.get("iterations", 0)) >= int(marker.get("iterations", 0))
    )
    if run_dir.exists() and not keep:
        shutil.rmtree(run_dir)
    run_dir.mkdir(parents=True, exist_ok=True)
    record = {"identity": identity, "iterations": int(parameters.get("iterations", 0))}
    atomic.write_text(run_dir / RUN_MARKER, json.dumps(record, indent=1, sort_keys=True) + "\n")
    return keep and (run_dir / "checkpoint.pt").exists()


def _effective(parameters, defaults):
    """The configuration a run gets: the notebook's defaults under its parameters, less the
    paths that name the run (so equal configurations of two sweeps compare equal)."""
    merged = {**defaults, **parameters}
    for key in ("run_dir", "output_dir"):
        merged.pop(key, None)
    return _canonical(merged)


def find_twin(sweep_name, parameters, inputs, dataset, reports_dir="reports", defaults=None):
    """The data folder of a finished variant of *another* sweep of ``dataset`` that ran the
    same configuration with the same inputs (the paper's configuration is in both sweeps), or None."""
    defaults = notebook_defaults() if defaults is None else defaults
    wanted = _effective(parameters, defaults)
    ablations = sweep_dir(sweep_name, dataset, reports_dir).parent
    for marker_path in sorted(ablations.glob(f"*/*_data/{DONE_MARKER}")):
        if marker_path.parent.parent.name == sweep_name:
            continue
        marker = _read_json(marker_path)
        if not marker or marker.get("inputs") != _canonical(inputs):
            continue
        if _effective(marker.get("parameters", {}), defaults) != wanted:
            continue
        if is_done(marker_path.parent, marker["parameters"], inputs):
            return marker_path.parent
    return None


def _copy_twin(twin_data_dir, data_dir, name):
    """Copy a twin's data folder and its report page under ``name``; return (html, ipynb), the
    executed notebook being that of an older layout (reports are HTML only now) or None."""
    if data_dir.exists():
        shutil.rmtree(data_dir)
    shutil.copytree(twin_data_dir, data_dir)
    (data_dir / DONE_MARKER).unlink(missing_ok=True)
    twin_name = twin_data_dir.name[: -len("_data")]
    pages = []
    for suffix in (".html", ".ipynb"):
        source = twin_data_dir.parent / f"{twin_name}{suffix}"
        target = data_dir.parent / f"{name}{suffix}"
        if source.is_file():
            shutil.copyfile(source, target)
            pages.append(target)
        else:
            pages.append(None)
    return tuple(pages)


# --------------------------------------------------------------------------- running


@dataclass
class SweepPaths(study.StudyPaths):
    """The study's paths with the reports of one sweep in ``reports/<dataset>/ablations/<sweep>/``.

    :func:`motion_transition.study.run_notebook` publishes into ``paths.dataset_dir(dataset)``
    under the notebook's own name, so a variant is run from a copy of 02_sampler named after
    it, with these paths.
    """

    sweep_dir: Path | None = None

    def dataset_dir(self, dataset):
        super().dataset_dir(dataset)  # the same check of the name
        return self.sweep_dir


def sweep_dir(sweep_name, dataset, reports_dir="reports"):
    """``reports/<dataset>/ablations/<sweep>/`` (relative paths are under the repository root)."""
    reports = Path(reports_dir)
    if not reports.is_absolute():
        reports = study.REPO_ROOT / reports
    return study.StudyPaths.default(reports_dir=reports).dataset_dir(dataset) / "ablations" / sweep_name


def _variant_source(sampler_py, target):
    """Copy the sampler notebook to ``target`` (the name the runner publishes under)."""
    target.parent.mkdir(parents=True, exist_ok=True)
    text = Path(sampler_py).read_text(encoding="utf-8")
    if not target.exists() or target.read_text(encoding="utf-8") != text:
        atomic.write_text(target, text)
    return hashlib.sha256(text.encode()).hexdigest()


def run_sweep(sweep_name, variants, base_parameters, dataset, reports_dir="reports", build_dir=None, only=None,
              force=False, notebooks_dir=None, runner=None, share=True):
    """Run (or reuse, or resume) every variant of a sweep; return one record per variant.

    ``variants``: :class:`Variant` objects (or their names in the sweep). Each gets
    ``base_parameters`` + its own, with ``dataset``, ``run_dir`` and ``output_dir`` set here.
    ``only``: names to keep of ``variants``. ``force``: rerun from scratch even when done.
    ``runner``: the execution function, :func:`motion_transition.study.run_notebook` by default
    (tests pass a fake one with its signature). ``share``: a variant not done here whose exact
    configuration another sweep of the data set has finished (the paper's ``paper-s0`` is in
    both sweeps) is copied from it instead of trained again; its marker says ``copied_from``.

    Each record: ``variant``, ``group``, ``status`` ("reused", "copied", "ok" or "failed"), ``wall_s``,
    ``parameters``, ``data_dir``, ``html``, ``summary`` (paths as the notebooks see them, or None)
    and ``error`` (the runner's message for a failure). A failing variant does not stop the
    others; the executed notebook is kept in ``build/ablations/<dataset>/<sweep>/failed/``.
    """
    runner = runner or study.run_notebook
    known = {variant.name: variant for variant in get_sweep(sweep_name)}
    chosen = [known[v] if isinstance(v, str) and v in known else v for v in variants]
    for variant in chosen:
        if not isinstance(variant, Variant):
            raise ValueError(f"sweep {sweep_name} has no variant {variant!r}; known: {', '.join(known)}")
    if only:
        missing = set(only) - {variant.name for variant in chosen}
        if missing:
            raise ValueError(f"--only names variants not in the sweep: {', '.join(sorted(missing))}")
        chosen = [variant for variant in chosen if variant.name in set(only)]

    root = study.REPO_ROOT
    build_dir = build_dir or repository.build_dir()
    build = Path(build_dir) if Path(build_dir).is_absolute() else root / build_dir
    scratch = build / "ablations" / dataset / sweep_name
    target_dir = sweep_dir(sweep_name, dataset, reports_dir)
    paths = SweepPaths(root=root, notebooks_dir=Path(notebooks_dir or root / "notebooks").resolve(),
                       reports_dir=target_dir.parents[2], build_dir=scratch, sweep_dir=target_dir)
    sampler_py = paths.notebooks_dir / f"{SAMPLER_NOTEBOOK}.py"
    declared = notebook_defaults(sampler_py)
    if runner is study.run_notebook:
        study.check_kernel()

    records = []
    for number, variant in enumerate(chosen, start=1):
        data_dir = target_dir / f"{variant.name}_data"
        run_dir = build / "runs" / dataset / "ablations" / sweep_name / variant.name
        parameters = {**copy.deepcopy(dict(base_parameters)), **copy.deepcopy(variant.parameters)}
        parameters.update(dataset=dataset, run_dir=paths.for_notebook(run_dir),
                          output_dir=paths.for_notebook(data_dir))
        check_parameters(parameters, declared)
        record = {"variant": variant.name, "group": variant.group, "status": None, "wall_s": 0.0,
                  "parameters": parameters, "data_dir": paths.for_notebook(data_dir), "html": None,
                  "summary": None, "error": None}
        label = f"[{number}/{len(chosen)}] {sweep_name}/{variant.name}"
        html_path = target_dir / f"{variant.name}.html"
        inputs = input_fingerprint(parameters, root)
        if not force and is_done(data_dir, parameters, inputs):
            marker = _read_json(data_dir / DONE_MARKER)
            record.update(status="reused", wall_s=marker.get("wall_s", 0.0),
                          summary=paths.for_notebook(data_dir / "summary.json"),
                          html=paths.for_notebook(html_path) if html_path.exists() else None)
            print(f"{label} ... reused ({marker.get('date', '?')})", flush=True)
            records.append(record)
            continue
        twin = None if force or not share else find_twin(sweep_name, parameters, inputs, dataset, reports_dir, declared)
        if twin is not None:
            html, ipynb = _copy_twin(twin, data_dir, variant.name)
            twin_marker = _read_json(twin / DONE_MARKER)
            marker = {**twin_marker, "sweep": sweep_name, "variant": variant.name, "parameters": _canonical(parameters),
                      "copied_from": paths.for_notebook(twin)}
            atomic.write_text(data_dir / DONE_MARKER, json.dumps(marker, indent=1, sort_keys=True) + "\n")
            record.update(status="copied", wall_s=marker.get("wall_s", 0.0),
                          summary=paths.for_notebook(data_dir / "summary.json"),
                          html=paths.for_notebook(html) if html else None)
            result = study.NotebookResult(variant.name, "ok", float(marker.get("wall_s", 0.0)), marker.get("date", ""),
                                          parameters.get("profile", "sweep"), parameters, html=html, ipynb=ipynb,
                                          data_dir=data_dir)
            if html is not None:
                study.update_index(target_dir, f"{dataset} / ablations / {sweep_name}", result)
            print(f"{label} ... copied from {paths.for_notebook(twin)} (the same configuration)", flush=True)
            records.append(record)
            continue
        if force and run_dir.exists():
            shutil.rmtree(run_dir)
        resumed = prepare_run_dir(run_dir, parameters, inputs)
        if resumed:
            label += " (resuming its checkpoint)"
        source_sha = _variant_source(sampler_py, scratch / "source" / f"{variant.name}.py")
        result = runner(scratch / "source" / f"{variant.name}.py", parameters, paths,
                        profile=parameters.get("profile", "sweep"), label=label)
        record["wall_s"] = round(result.wall_s, 1)
        if result.ok and (data_dir / "summary.json").is_file():
            marker = {"sweep": sweep_name, "variant": variant.name, "parameters": _canonical(parameters),
                      "inputs": _canonical(inputs),
                      "date": result.date, "wall_s": round(result.wall_s, 1), "notebook_sha256": source_sha}
            atomic.write_text(data_dir / DONE_MARKER, json.dumps(marker, indent=1, sort_keys=True) + "\n")
            record.update(status="ok", summary=paths.for_notebook(data_dir / "summary.json"),
                          html=paths.for_notebook(result.html) if result.html else None)
        else:
            record["status"] = "failed"
            record["error"] = result.message() if not result.ok else f"{variant.name}: no summary.json written"
        study.update_index(target_dir, f"{dataset} / ablations / {sweep_name}", result)
        records.append(record)
    return records


def failures(records):
    """The error messages of the failed records (empty if none failed)."""
    return [record["error"] for record in records if record["status"] == "failed"]


# --------------------------------------------------------------------------- collecting

TABLE_COLUMNS = ["variant", "group", "seed", "section", "method", "metric", "length", "condition", "value"]


def _summaries(sweep_name, dataset, reports_dir, variants):
    directory = sweep_dir(sweep_name, dataset, reports_dir)
    names = None if variants is None else [v.name if isinstance(v, Variant) else v for v in variants]
    order = {variant.name: i for i, variant in enumerate(SWEEPS.get(sweep_name, ()))}
    found = sorted(directory.glob("*_data/summary.json"),
                   key=lambda p: (order.get(p.parent.name[: -len("_data")], len(order)), p.parent.name))
    for path in found:
        name = path.parent.name[: -len("_data")]
        if names is not None and name not in names:
            continue
        summary = _read_json(path)
        if summary is not None:
            yield name, path.parent, summary


def summary_rows(variant, summary, losses=None):
    """The long-table rows of one variant's ``summary.json`` (and its loss log)."""
    seed = summary.get("seed")
    base = {"variant": variant, "group": group_of(variant), "seed": seed}
    rows = []

    def add(section, method, metric, value, length=None, condition=None):
        if isinstance(value, (int, float)) and not isinstance(value, bool):
            rows.append({**base, "section": section, "method": method, "metric": metric,
                         "length": length, "condition": condition, "value": float(value)})

    for method, per_metric in summary.get("benchmark", {}).items():
        if isinstance(per_metric, dict):
            for metric, values in per_metric.items():
                for n, value in values.items():
                    add("benchmark", method, metric, value, length=int(n))
    for record in summary.get("far_targets", []):
        for metric, value in record.items():
            if metric not in ("method", "target"):
                add("far_targets", record.get("method"), metric, value, condition=record.get("target"))
    for record in summary.get("changed_duration", []):
        for metric, value in record.items():
            if metric not in ("method", "frames", "speed", "n_windows"):
                add("changed_duration", record.get("method"), metric, value, length=int(record["frames"]),
                    condition=record.get("speed"))
    schedule = summary.get("schedule", {})
    for metric in ("iterations_done", "training_seconds", "epochs"):
        add("training", "model", metric, schedule.get(metric))
    if losses is not None and len(losses) and "loss" in losses:
        add("training", "model", "final_loss", float(losses["loss"].iloc[-1]))
    return rows


def collect_sweep(sweep_name, dataset, reports_dir="reports", variants=None):
    """Every variant's ``summary.json`` of a sweep in one long table.

    Columns: ``variant``, ``group`` (the name without its seed suffix), ``seed``, ``section``
    ("benchmark", "far_targets", "changed_duration", "training"), ``method`` ("model",
    "interp", "ground_truth"), ``metric``, ``length`` (transition frames: the benchmark length,
    or the requested duration), ``condition`` (the far target's factor, "2x", or the duration's
    speed), ``value``. ``variants``: names (or :class:`Variant`) to keep; None keeps all found.
    """
    rows = []
    for name, data_dir, summary in _summaries(sweep_name, dataset, reports_dir, variants):
        losses_path = data_dir / "losses.csv"
        losses = pd.read_csv(losses_path) if losses_path.is_file() else None
        rows.extend(summary_rows(name, summary, losses))
    table = pd.DataFrame(rows, columns=TABLE_COLUMNS)
    table["length"] = table["length"].astype("Int64")
    table["seed"] = table["seed"].astype("Int64")
    return table


def collect_losses(sweep_name, dataset, reports_dir="reports", variants=None):
    """The ``losses.csv`` of every variant, stacked, with ``variant``, ``group`` and ``seed``."""
    frames = []
    for name, data_dir, summary in _summaries(sweep_name, dataset, reports_dir, variants):
        path = data_dir / "losses.csv"
        if path.is_file():
            log = pd.read_csv(path)
            log.insert(0, "seed", summary.get("seed"))
            log.insert(0, "group", group_of(name))
            log.insert(0, "variant", name)
            frames.append(log)
    return pd.concat(frames, ignore_index=True) if frames else pd.DataFrame(columns=["variant", "group", "seed", "step", "loss"])


def collect_configs(sweep_name, dataset, reports_dir="reports", variants=None):
    """``{variant: sampler config}`` as each run recorded it (``summary.json``'s ``config``)."""
    return {name: summary.get("config", {}) for name, _, summary in _summaries(sweep_name, dataset, reports_dir, variants)}


# --------------------------------------------------------------------------- analysis


def setting_label(table):
    """A readable label of each row's setting: "30 frames" (a length) or "target 2x" (a condition)."""
    length = table["length"].astype("string").fillna("")
    condition = table["condition"].astype("string").fillna("")
    return np.where(length != "", length + " frames", np.where(condition != "", "target " + condition, ""))


def seed_spread(table, by=("section", "method", "metric", "length", "condition")):
    """Per group and measurement: mean, min, max, range (max − min) and number of seeds."""
    keys = ["group", *by]
    table = table.copy()
    for key in by:  # groupby drops rows whose key is missing
        table[key] = table[key].astype(object).where(table[key].notna(), "")
    grouped = table.groupby(keys, sort=False)["value"]
    out = grouped.agg(mean="mean", min="min", max="max", n_seeds="count").reset_index()
    out["range"] = out["max"] - out["min"]
    return out


def compare_to_reference(table, reference="paper", section="benchmark", method="model", metrics=None):
    """Each group's mean against the ``reference`` group's, with the seed spread.

    ``exceeds`` is True when |difference| is larger than the seed spread: the largest range over
    seeds of the reference group and of the group itself (groups run with one seed have range
    0). It is None (not judged) when the reference has fewer than two seeds.
    """
    sub = table[(table["section"] == section) & (table["method"] == method)]
    if metrics is not None:
        sub = sub[sub["metric"].isin(metrics)]
    spread = seed_spread(sub)
    keys = ["section", "method", "metric", "length", "condition"]
    ref = spread[spread["group"] == reference].set_index(keys)
    rows = []
    for _, row in spread[spread["group"] != reference].iterrows():
        key = tuple(row[k] for k in keys)
        if key not in ref.index:
            continue
        r = ref.loc[key]
        difference = row["mean"] - r["mean"]
        noise = max(float(r["range"]), float(row["range"]))
        judged = int(r["n_seeds"]) >= 2
        rows.append({"group": row["group"], "metric": row["metric"], "length": row["length"],
                     "condition": row["condition"], "mean": row["mean"], "reference_mean": r["mean"],
                     "difference": difference, "relative": difference / r["mean"] if r["mean"] else np.nan,
                     "seed_spread": noise, "reference_seeds": int(r["n_seeds"]), "n_seeds": int(row["n_seeds"]),
                     "exceeds": (abs(difference) > noise) if judged else None})
    return pd.DataFrame(rows)


def describe_comparison(comparison, reference="paper"):
    """Markdown sentences, one per group, saying which differences exceed the seed spread."""
    if comparison.empty:
        return f"No variant shares a measurement with the reference `{reference}`: nothing to compare."
    lines = []
    for group, rows in comparison.groupby("group", sort=False):
        def label(r):
            if r["length"] != "":
                where = f"{r['metric']}@{r['length']}"
            else:
                where = f"{r['metric']} ({r['condition']})" if r["condition"] != "" else str(r["metric"])
            return f"{where} {r['difference']:+.3g}"
        judged = rows[rows["exceeds"].notna()]
        if judged.empty:
            lines.append(f"- **{group}** vs `{reference}`: not judged, the reference was run with "
                         f"{int(rows['reference_seeds'].max())} seed(s), so there is no seed spread to compare with "
                         f"(differences: {', '.join(label(r) for _, r in rows.iterrows())}).")
            continue
        above = judged[judged["exceeds"].astype(bool)]
        below = judged[~judged["exceeds"].astype(bool)]
        text = f"- **{group}** vs `{reference}`: "
        if len(above):
            text += (f"{len(above)} of {len(judged)} differences exceed the seed spread "
                     f"({', '.join(label(r) for _, r in above.iterrows())})")
        else:
            text += f"none of the {len(judged)} differences exceeds the seed spread"
        if len(below) and len(above):
            text += f"; within it: {', '.join(label(r) for _, r in below.iterrows())}"
        lines.append(text + ".")
    return "\n".join(lines)


def noise_decay_curve(config, dts):
    """``λ(dt)`` of a sampler configuration (a dict with the z_target knobs, as in
    ``summary.json``'s ``config`` or a variant's parameters): 0 without target noise, 1 at every
    dt for constant noise, else :func:`motion_transition.model.target_noise_scale`."""
    from .model import target_noise_scale

    dts = np.asarray(dts, dtype=float)
    if not config.get("target_noise", True):
        return np.zeros(len(dts))
    if not config.get("noise_decay", True):
        return np.ones(len(dts))
    return target_noise_scale(dts, config.get("t_zero", 5.0), config.get("t_period", 30.0)).numpy().astype(float)


def time_embedding_map(config, dts, total_size=None):
    """``z_dt`` (len(dts), encoding size) of a configuration; zeros without the embedding."""
    from .model import time_to_arrival_embedding

    total = total_size or config.get("encoding_size", SamplerConfig.encoding_size)
    if not config.get("time_embedding", True):
        return np.zeros((len(dts), total))
    return time_to_arrival_embedding(np.asarray(dts, dtype=float), int(config.get("time_embedding_size", 256)), total,
                                     float(config.get("time_embedding_clamp", SamplerConfig.time_embedding_clamp))).numpy()


def variant_config(variant, defaults=None):
    """A variant's sampler knobs merged over 02_sampler's defaults (for plots before a run)."""
    defaults = notebook_defaults() if defaults is None else defaults
    return {**defaults, **variant.parameters}


# --------------------------------------------------------------------------- figures


def _spread_of(table, section, metric, method):
    sub = table[(table["section"] == section) & (table["metric"] == metric) & (table["method"] == method)]
    return seed_spread(sub)


def spread_bars(ax, table, metric, section="benchmark", method="model", hue="length", reference=None):
    """Bars of ``metric`` per group (x), one bar per ``hue`` value ("length" or "condition"),
    at the mean over seeds with the min-max range as error bars. ``reference``: a method
    (say "interp") drawn as an extra group at the right."""
    spread = _spread_of(table, section, metric, method)
    if reference is not None:
        extra = _spread_of(table, section, metric, reference)
        extra = extra.groupby([hue], sort=False)[["mean", "min", "max"]].mean().reset_index()
        extra["group"] = reference
        spread = pd.concat([spread, extra], ignore_index=True)
    groups = list(dict.fromkeys(spread["group"]))
    hues = sorted(set(spread[hue]), key=lambda v: (isinstance(v, str), v))
    width = 0.8 / max(1, len(hues))
    for j, h in enumerate(hues):
        rows = spread[spread[hue] == h].set_index("group").reindex(groups)
        x = np.arange(len(groups)) + (j - (len(hues) - 1) / 2) * width
        err = np.vstack([rows["mean"] - rows["min"], rows["max"] - rows["mean"]]).clip(min=0)
        ax.bar(x, rows["mean"], width, yerr=err, capsize=2, label=f"{h} frames" if hue == "length" else f"target {h}")
    ax.set_xticks(np.arange(len(groups)), groups, rotation=45, ha="right")
    ax.set_title(f"{metric} ({section}, {method})")
    ax.legend(fontsize=7)
    return spread


def spread_lines(ax, table, metric, section="changed_duration", method="model", groups=None):
    """``metric`` against ``length`` (frames), one line per group at the seed mean with the
    min-max range as error bars."""
    spread = _spread_of(table, section, metric, method)
    for group in groups or list(dict.fromkeys(spread["group"])):
        rows = spread[spread["group"] == group].sort_values("length")
        if rows.empty:
            continue
        err = np.vstack([rows["mean"] - rows["min"], rows["max"] - rows["mean"]]).clip(min=0)
        ax.errorbar(rows["length"].astype(float), rows["mean"], yerr=err, marker="o", capsize=3, label=group)
    ax.set(xlabel="frames", ylabel=metric, title=f"{metric} ({section}, {method})")
    ax.legend(fontsize=7)
    return spread


def plot_losses(ax, losses, column="loss"):
    """Every variant's training curve; one colour per group, one line style per seed."""
    styles = ["-", "--", ":", "-."]
    colours = {g: f"C{i % 10}" for i, g in enumerate(dict.fromkeys(losses["group"]))}
    for variant, log in losses.groupby("variant", sort=False):
        seed_index = list(dict.fromkeys(losses[losses["group"] == log["group"].iloc[0]]["variant"])).index(variant)
        # A short run logs a point or two, which a bare line would not draw at all.
        ax.plot(log["step"], log[column], styles[seed_index % len(styles)], color=colours[log["group"].iloc[0]],
                label=variant, marker="o" if len(log) < 30 else None, markersize=3)
    ax.set(xlabel="iteration", ylabel=column, yscale="log", title=f"training {column} of every variant")
    ax.legend(fontsize=7, ncol=2)


# --------------------------------------------------------------------------- command line


def build_parser():
    parser = argparse.ArgumentParser(prog="python -m motion_transition.sweeps",
                                     description="Run an ablation sweep of 02_sampler and gather its results.")
    add = parser.add_argument
    add("--sweep", required=True, choices=sorted(SWEEPS))
    add("--profile", default="tiny", choices=sorted(SWEEP_PROFILES), help="sweep budget (default: %(default)s)")
    add("--dataset", help="data set, overriding the profile's")
    add("--data", metavar="PATH", help="data set location (data_path)")
    add("--only", metavar="NAMES", help="comma-separated variants to run (default: the profile's list)")
    add("--all", action="store_true", help="run every variant of the sweep")
    add("-p", "--parameter", action="append", default=[], metavar="KEY=VALUE",
        help="02_sampler parameter for every variant; VALUE is JSON if it parses (repeatable)")
    add("--reports-dir", default="reports")
    add("--build-dir", default=None, help=f"default: ${repository.BUILD_DIR_ENV} or build/")
    add("--force", action="store_true", help="rerun variants from scratch even when done")
    add("--list", action="store_true", help="only list the sweep's variants")
    return parser


def main(argv=None):
    args = build_parser().parse_args(argv)
    if args.build_dir is not None:
        os.environ[repository.BUILD_DIR_ENV] = str(Path(args.build_dir).resolve())
    if args.list:
        default = set(SWEEP_PROFILES[args.profile]["variants"].get(args.sweep) or [v.name for v in get_sweep(args.sweep)])
        for variant in get_sweep(args.sweep):
            mark = "*" if variant.name in default else " "
            print(f"{mark} {variant.name:12s} {json.dumps(variant.parameters)}  {variant.description}")
        print(f"(* = run by default under --profile {args.profile})")
        return 0
    try:
        overrides = dict(study.parse_override(text) for text in args.parameter)
        for key in ("dataset", "run_dir", "output_dir"):
            if key in overrides:
                raise ValueError(f"parameter {key!r} is set by the sweep; use --dataset for the data set")
        base = base_parameters(args.profile, args.dataset, args.data, overrides)
        names = [n.strip() for n in (args.only or "").split(",") if n.strip()]
        variants = get_sweep(args.sweep) if args.all else select_variants(args.sweep, names, args.profile)
        records = run_sweep(args.sweep, variants, base, base["dataset"], args.reports_dir, args.build_dir,
                            force=args.force)
    except (KeyError, ValueError, RuntimeError) as error:
        print(f"sweeps: {error.args[0] if error.args else error}", file=sys.stderr)
        return 2
    table = collect_sweep(args.sweep, base["dataset"], args.reports_dir, [r["variant"] for r in records])
    wide = table[(table["section"] == "benchmark") & (table["method"] == "model") & table["metric"].isin(["L2P", "foot_skate"])]
    if len(wide):
        print(wide.pivot_table(index="variant", columns=["metric", "length"], values="value").round(4).to_string())
    bad = failures(records)
    for message in bad:
        print(f"sweeps: {message}", file=sys.stderr)
    print(f"{len(records) - len(bad)} of {len(records)} variant(s) ok; reports in "
          f"{study._shown(sweep_dir(args.sweep, base['dataset'], args.reports_dir))}")
    return 1 if bad else 0


if __name__ == "__main__":
    sys.exit(main())
