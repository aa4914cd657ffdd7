"""Ablation sweeps of the sampler's two schedules: ``z_target`` and ``z_dt``.

The paper ablates neither the scheduled target noise ``z_target`` nor the time-to-arrival
embedding ``z_dt`` (spec sections 3 and 5); this study does. A sweep is a list of
:class:`Variant` objects, each a set of parameters for the sampler training notebook
``notebooks/02_sampler.py``; one variant is one papermill execution of that notebook, run
through the study runner's own :func:`motion_transition.study.runner.run_notebook`, so that it is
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

import copy
import hashlib
import json
import re
import shutil
from dataclasses import dataclass, field
from pathlib import Path

from motion_transition.models.model import SamplerConfig
from motion_transition.study import runner as study
from motion_transition.study.notebooks import parameter_defaults
from motion_transition.study.profiles import DATA_PATHS, expand_paths
from motion_transition.util import atomic, repository

SAMPLER_NOTEBOOK = "02_sampler"
DONE_MARKER = "sweep_done.json"
RUN_MARKER = "sweep_run.json"

# 02_sampler parameters that do not change the trained weights. A change of any other one
# means that a checkpoint in the run folder belongs to another configuration.
NON_TRAINING = frozenset({"output_dir", "profile", "cache_dir", "evaluate", "robustness", "release_checkpoint",
                          "n_examples", "n_samples", "max_minutes", "checkpoint_every", "iterations",
                          "evaluation_threads", "realtime_latency"})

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


def _noise(target_noise=SamplerConfig.target_noise, std=SamplerConfig.target_noise_std, t_zero=SamplerConfig.t_zero,
           t_period=SamplerConfig.t_period, decay=SamplerConfig.noise_decay):
    """Every z_target knob, so that a variant does not depend on the base parameters."""
    return {"target_noise": target_noise, "target_noise_std": std, "t_zero": t_zero, "t_period": t_period,
            "noise_decay": decay}


def _embedding(on=SamplerConfig.time_embedding, size=SamplerConfig.time_embedding_size, clamp=SamplerConfig.time_embedding_clamp):
    """Every z_dt knob."""
    return {"time_embedding": on, "time_embedding_size": size, "time_embedding_clamp": clamp}


def _seeded(group: str, parameters: dict, description: str, seeds=(0, 1, 2)) -> tuple:
    """The variants ``<group>-s<k>``: one configuration under each seed."""
    return tuple(Variant(f"{group}-s{k}", {**parameters, "seed": k}, f"{description} (seed {k})") for k in seeds)


PAPER_NOISE = "the paper's schedule: std 0.5, no noise within 5 frames of the target, full noise from 30"
PAPER_EMBEDDING = "the paper's sinusoid, d = 256, with dt clamped at 30 frames (the longest trained transition)"

Z_TARGET_VARIANTS = (
    *_seeded("paper", _noise(), PAPER_NOISE),
    *_seeded("none", _noise(target_noise=False), "no target noise at all"),
    Variant("constant", _noise(decay=False), "noise of std 0.5 at every dt, even at the target (λ = 1)"),
    Variant("t_zero=0", _noise(t_zero=0.0), "noise fades to zero only at the target itself"),
    Variant("t_zero=10", _noise(t_zero=10.0), "the last 10 frames are noise-free"),
    Variant("t_period=15", _noise(t_period=15.0), "full noise only from 15 frames away (a shorter ramp)"),
    Variant("t_period=60", _noise(t_period=60.0), "a longer ramp: never full noise inside the 5-30 training range"),
    Variant("std=0.25", _noise(std=0.25), "half the paper's noise"),
    Variant("std=1.0", _noise(std=1.0), "twice the paper's noise (std 1, which is also 'variance 1')"),
)

Z_DT_VARIANTS = (
    *_seeded("paper", _embedding(), PAPER_EMBEDDING),
    *_seeded("none", _embedding(on=False), "no time-to-arrival embedding: the sampler must infer dt itself"),
    Variant("d=64", _embedding(size=64), "d = 64: only the first 64 of the 256 encoding dims get the sinusoid"),
    Variant("d=128", _embedding(size=128), "d = 128"),
    Variant("clamp=0", _embedding(clamp=0.0), "no clamp: long transitions get embeddings never seen in training"),
    Variant("clamp=45", _embedding(clamp=45.0), "dt clamped at 45 frames, beyond the trained 30"),
)



def _size(lstm_size: int):
    """The sampler at another LSTM width with its encoders (and the encoding that ``z_dt`` and
    ``z_target`` are added to) scaled alike; the decoder keeps the paper's widths."""
    scale = lstm_size / SamplerConfig.lstm_size
    return {"lstm_size": lstm_size, "encoder_hidden": int(SamplerConfig.encoder_hidden * scale),
            "encoding_size": int(SamplerConfig.encoding_size * scale),
            "time_embedding_size": int(SamplerConfig.time_embedding_size * scale)}


PAPER_SIZE = "the paper's sampler: LSTM 1024, encoders 512 -> 256"

LSTM_SIZE_VARIANTS = (
    *_seeded("paper", {**_noise(), **_embedding()}, PAPER_SIZE, seeds=(0, 1)),
    Variant("lstm=512", _size(512), "LSTM 512, encoders 256 -> 128, z_dt of 128 dims: a quarter of the LSTM's products"),
    Variant("lstm=256", _size(256), "LSTM 256, encoders 128 -> 64, z_dt of 64 dims: a sixteenth"),
)

SWEEPS = {"z_target": Z_TARGET_VARIANTS, "z_dt": Z_DT_VARIANTS, "lstm_size": LSTM_SIZE_VARIANTS}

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
        "variants": {"z_target": ["paper-s0", "none-s0"], "z_dt": ["paper-s0", "none-s0"],
                     "lstm_size": ["paper-s0", "lstm=256"]},
    },
    "full": {
        "description": "Bandai-Namco-2, 500 iterations of batch 32 per variant, at most 30 min each (~30 min a variant)",
        "dataset": "bandai-namco-2",
        "parameters": {"manifold_checkpoint": "checkpoints/{dataset}/manifold.pt", "cache_dir": "{build}/cache",
                       "iterations": 500,
                       "batch_size": 32, "max_minutes": 30.0, "checkpoint_every": 50, "evaluate": True,
                       "robustness": True, "release_checkpoint": "", "n_examples": 1, "n_samples": 3, "seed": 0},
        "variants": {"z_target": None, "z_dt": None, "lstm_size": None},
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
    :data:`motion_transition.study.profiles.DATA_PATHS` unless ``data_path`` is given); values of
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


def sampler_defaults(notebooks_dir=None) -> dict:
    """The parameters (with defaults) of the sampler notebook every variant runs."""
    return parameter_defaults(Path(notebooks_dir or study.REPO_ROOT / "notebooks") / f"{SAMPLER_NOTEBOOK}.py")


def check_parameters(parameters, known):
    """Fail on parameters the sampler notebook does not declare (the runner would drop them)."""
    unknown = sorted(set(parameters) - set(known))
    if unknown:
        raise ValueError(f"{SAMPLER_NOTEBOOK} declares no parameter {', '.join(unknown)}")


def _canonical(obj):
    """``obj`` as JSON would give it back (tuples become lists, keys strings)."""
    return json.loads(json.dumps(obj, sort_keys=True, default=str))


def read_json(path):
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
    try:
        return {"manifold_sha256": atomic.file_sha256(path)}
    except OSError:
        return {"manifold_sha256": None}


def is_done(data_dir, parameters, inputs=None):
    """Whether ``data_dir`` holds a finished run of exactly ``parameters`` (and ``inputs``,
    see :func:`input_fingerprint`, when given)."""
    data_dir = Path(data_dir)
    marker = read_json(data_dir / DONE_MARKER)
    summary = read_json(data_dir / "summary.json")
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
    marker = read_json(run_dir / RUN_MARKER)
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
    defaults = sampler_defaults() if defaults is None else defaults
    wanted = _effective(parameters, defaults)
    ablations = sweep_dir(sweep_name, dataset, reports_dir).parent
    for marker_path in sorted(ablations.glob(f"*/*_data/{DONE_MARKER}")):
        if marker_path.parent.parent.name == sweep_name:
            continue
        marker = read_json(marker_path)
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

    :func:`motion_transition.study.runner.run_notebook` publishes into ``paths.dataset_dir(dataset)``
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
    ``runner``: the execution function, :func:`motion_transition.study.runner.run_notebook` by default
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
    declared = parameter_defaults(sampler_py)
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
            marker = read_json(data_dir / DONE_MARKER)
            record.update(status="reused", wall_s=marker.get("wall_s", 0.0),
                          summary=paths.for_notebook(data_dir / "summary.json"),
                          html=paths.for_notebook(html_path) if html_path.exists() else None)
            print(f"{label} ... reused ({marker.get('date', '?')})", flush=True)
            records.append(record)
            continue
        twin = None if force or not share else find_twin(sweep_name, parameters, inputs, dataset, reports_dir, declared)
        if twin is not None:
            html, ipynb = _copy_twin(twin, data_dir, variant.name)
            twin_marker = read_json(twin / DONE_MARKER)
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
