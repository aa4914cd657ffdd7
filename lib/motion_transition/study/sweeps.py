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

Scale. A profile may run a sweep at a smaller LSTM (:func:`at_scale`: the ``full`` profile runs
``z_target`` and ``z_dt`` at LSTM 512, encoders 256 -> 128) and add paper-size runs of its key
variants, named ``<group>@1024-s<k>`` (:func:`paper_size_check`), to check that the scaled
sweep's conclusions hold at the paper's size. Variants that set the ``z_dt`` size keep their
fraction of the encoding and are named by the size that runs (``d=64`` is ``d=32`` at 512).

Cost of one variant (see :data:`SWEEP_PROFILES`):

* ``tiny`` (synthetic data, 10 iterations of batch 4, benchmark and robustness checks on the
  small synthetic test split): about 40-60 s of wall time on one CPU core, most of it kernel
  start-up, evaluation and the HTML export (measured: see the sweep's ``index.html``);
* ``full`` (Bandai-Namco-2, the full sampler recipe at batch 128, two variants at a time on one
  thread each): see the profile's comment for its budget and the README for what it cost.
  A variant interrupted (a session ends) resumes from its run folder's checkpoint.

Command line::

    python -m motion_transition.sweeps --sweep z_target|z_dt --profile tiny|full
        [--dataset NAME] [--data PATH] [--only v1,v2 | --all] [-p key=value ...]
        [--jobs N] [--reports-dir reports] [--build-dir build] [--force] [--list]
"""

from __future__ import annotations

import concurrent.futures
import copy
import hashlib
import json
import multiprocessing
import shutil
import threading
from dataclasses import dataclass
from pathlib import Path

from motion_transition.models import checkpoints
from motion_transition.study import reports as study_reports
from motion_transition.study import runner as study
from motion_transition.study.notebooks import parameter_defaults
from motion_transition.study.profiles import DATA_PATHS, expand_paths
from motion_transition.study.variant_pages import write_variant_page
from motion_transition.util import atomic, repository
from motion_transition.study.sweep_variants import (LSTM_SIZE_VARIANTS, SEED_SUFFIX, SWEEP_PROFILES, SWEEPS,
                                                    Z_DT_VARIANTS, Z_TARGET_VARIANTS, Variant, at_scale, get_sweep,
                                                    group_of, paper_size_check, profile_jobs, profile_variants,
                                                    select_variants, sweep_profile)

SAMPLER_NOTEBOOK = "02_sampler"
DONE_MARKER = "sweep_done.json"
RUN_MARKER = "sweep_run.json"
# A variant scored by content group after it trained (study.sweep_rescore), beside its summary.
BY_CONTENT_FILE = "by_content.json"

# 02_sampler parameters that do not change the trained weights. A change of any other one
# means that a checkpoint in the run folder belongs to another configuration.
NON_TRAINING = frozenset({"output_dir", "profile", "cache_dir", "evaluate", "robustness", "release_checkpoint",
                          "n_examples", "n_samples", "max_minutes", "checkpoint_every", "iterations",
                          "evaluation_threads", "realtime_latency",
                          # the folder itself: the same run folder may be spelled another way (a
                          # linked build folder, an absolute path)
                          "run_dir"})



def base_parameters(profile, dataset=None, data_path=None, overrides=None):
    """The 02_sampler parameters common to a sweep's variants under a sweep profile.

    ``dataset`` switches the data set (its default path from
    :data:`motion_transition.study.profiles.DATA_PATHS` unless ``data_path`` is given); values of
    ``overrides`` that are None are ignored, so that a notebook may pass its unset knobs.
    """
    spec = sweep_profile(profile)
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


def under_root(path, root=None):
    """``path`` itself when absolute, else under ``root`` (the repository's by default): the
    paths in parameters and markers are written as the notebooks see them."""
    return Path(path) if Path(path).is_absolute() else Path(root or study.REPO_ROOT) / path


def input_fingerprint(parameters, root=None):
    """What a run reads besides its parameters: the SHA-256 of the manifold checkpoint as first
    written (None if absent; :func:`checkpoints.origin_sha256`: a file converted to the safe
    format keeps its weights' name), so that a retrained manifold at the same path invalidates
    the variants."""
    path = parameters.get("manifold_checkpoint")
    if not path:
        return {"manifold_sha256": None}
    try:
        return {"manifold_sha256": checkpoints.origin_sha256(under_root(path, root))}
    except (OSError, checkpoints.CheckpointError):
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


def clear_run_dir(run_dir):
    """Delete ``run_dir``, unless a process still trains in it (its ``.lock`` is held: then
    :class:`motion_transition.util.atomic.LockHeld`), which would go on writing a deleted folder."""
    run_dir = Path(run_dir)
    if run_dir.exists():
        with atomic.exclusive(run_dir / ".lock", wait=False):
            shutil.rmtree(run_dir)


def prepare_run_dir(run_dir, parameters, inputs=None):
    """Keep ``run_dir`` for resuming if its checkpoint was trained with these training
    parameters and inputs (and no more iterations than asked); empty it otherwise.
    Returns True if a checkpoint is kept to resume."""
    run_dir = Path(run_dir)
    identity = _training_identity(parameters, inputs)
    marker = read_json(run_dir / RUN_MARKER)
    keep = (
        marker is not None
        # older markers recorded the folder's spelling too; it is not part of the identity
        and {k: v for k, v in (marker.get("identity") or {}).items() if k not in NON_TRAINING} == identity
        and int(parameters.get("iterations", 0)) >= int(marker.get("iterations", 0))
    )
    if not keep:
        clear_run_dir(run_dir)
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


def retire_variants(sweep_name, names, dataset, reports_dir="reports"):
    """Delete the rendered reports of the variants ``names`` (``<name>.html``, ``<name>_data/``)
    and their rows in the sweep's index: for reports a changed recipe has superseded, which
    the sweep's notebooks would otherwise gather with the new ones. Run folders under
    ``build/`` are left alone. Returns the names that had a report or a row."""
    target_dir = sweep_dir(sweep_name, dataset, reports_dir)
    retired = set(study_reports.drop_from_index(target_dir, names)) if target_dir.is_dir() else set()
    for name in names:
        page, data_dir = target_dir / f"{name}.html", target_dir / f"{name}_data"
        if page.is_file():
            page.unlink()
            retired.add(name)
        if data_dir.is_dir():
            shutil.rmtree(data_dir)
            retired.add(name)
    return [name for name in names if name in retired]


def land_variants(sweep_name, names, dataset, source_reports_dir, reports_dir="reports"):
    """Copy the finished variants ``names`` of a sweep from another reports folder (a worktree's,
    another machine's) into ``reports_dir``: each one's page, data folder and index row. A
    variant that is not finished there (no done-marker, or its row not ``ok``) is refused
    before anything is copied. Returns the names landed."""
    source = sweep_dir(sweep_name, dataset, source_reports_dir)
    target = sweep_dir(sweep_name, dataset, reports_dir)
    rows = study_reports.load_index(source).get("notebooks", {})
    for name in names:
        if rows.get(name, {}).get("status") != "ok" or not (source / f"{name}_data" / DONE_MARKER).is_file():
            raise ValueError(f"{source}: {name} has not finished there (no ok row and done-marker); nothing landed")
    target.mkdir(parents=True, exist_ok=True)
    for name in names:
        staging = target / f".{name}_data.landing"
        if staging.exists():
            shutil.rmtree(staging)
        shutil.copytree(source / f"{name}_data", staging)
        atomic.swap_in_folder(staging, target / f"{name}_data")
    render_variant_pages(sweep_name, dataset, reports_dir, names)
    study_reports.add_to_index(target, {name: rows[name] for name in names})
    return list(names)


def _descriptions(sweep_name) -> dict:
    """``{variant: description}`` of every variant the sweep defines, at every scale it runs at."""
    out = {}
    for profile in ("full", "tiny", None):
        for variant in profile_variants(sweep_name, profile):
            out.setdefault(variant.name, variant.description)
    return out


def render_variant_pages(sweep_name, dataset, reports_dir="reports", names=None) -> list:
    """(Re)write the page of each finished variant of a sweep (all of them, or ``names``) from its
    committed data folder alone (:mod:`motion_transition.study.variant_pages`): no run folder,
    no training. Returns the pages written."""
    target = sweep_dir(sweep_name, dataset, reports_dir)
    if names is None:
        names = sorted(d.name[: -len("_data")] for d in target.glob("*_data") if (d / "summary.json").is_file())
    descriptions = _descriptions(sweep_name)
    return [write_variant_page(target / f"{name}_data", target / f"{name}.html", sweep_name, name,
                               descriptions.get(name, "")) for name in names]


def _variant_source(sampler_py, target):
    """Copy the sampler notebook to ``target`` (the name the runner publishes under)."""
    target.parent.mkdir(parents=True, exist_ok=True)
    text = Path(sampler_py).read_text(encoding="utf-8")
    if not target.exists() or target.read_text(encoding="utf-8") != text:
        atomic.write_text(target, text)
    return hashlib.sha256(text.encode()).hexdigest()


def run_in_a_process(py_path, parameters, paths, profile, label):
    """:func:`motion_transition.study.runner.run_notebook` in a process of its own (spawned, so it
    starts clean): papermill changes the working directory of the whole process while it
    runs, which two threads of one process must not do at once."""
    context = multiprocessing.get_context("spawn")
    with concurrent.futures.ProcessPoolExecutor(max_workers=1, mp_context=context) as pool:
        return pool.submit(study.run_notebook, py_path, parameters, paths, profile, label).result()


def check_jobs(jobs, parameters):
    """Refuse ``jobs`` > 1 unless each run's torch threads are fixed: a run left at the default
    (``threads = 0``: every core) beside another would make both crawl."""
    if jobs < 1:
        raise ValueError(f"jobs must be at least 1, not {jobs}")
    if jobs > 1:
        for key in ("threads", "evaluation_threads"):
            if int(parameters.get(key, 0) or 0) < 1:
                raise ValueError(f"{jobs} variants at once need {key} set (threads x jobs <= cores), "
                                 f"not {parameters.get(key, 0)!r}")


def run_sweep(sweep_name, variants, base_parameters, dataset, reports_dir="reports", build_dir=None, only=None,
              force=False, notebooks_dir=None, runner=None, share=True, jobs=1):
    """Run (or reuse, or resume) every variant of a sweep; return one record per variant.

    ``variants``: :class:`Variant` objects (or their names in the sweep). Each gets
    ``base_parameters`` + its own, with ``dataset``, ``run_dir`` and ``output_dir`` set here.
    ``only``: names to keep of ``variants``. ``force``: rerun from scratch even when done.
    ``runner``: the execution function, :func:`motion_transition.study.runner.run_notebook` by default
    (tests pass a fake one with its signature). ``share``: a variant not done here whose exact
    configuration another sweep of the data set has finished (the paper's ``paper-s0`` is in
    both sweeps) is copied from it instead of trained again; its marker says ``copied_from``.
    Every done-marker names the run folder that trained the variant (``trained_in``).
    ``jobs``: how many variants train at once (each in a process of its own with the real
    runner; in threads with a fake one); their records keep the sweep's order.

    Each record: ``variant``, ``group``, ``status`` ("reused", "copied", "ok" or "failed"), ``wall_s``,
    ``parameters``, ``data_dir``, ``html``, ``summary`` (paths as the notebooks see them, or None)
    and ``error`` (the runner's message for a failure). A failing variant does not stop the
    others; the executed notebook is kept in ``build/ablations/<dataset>/<sweep>/failed/``.
    """
    check_jobs(jobs, base_parameters)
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
    real_runner = runner is study.run_notebook
    if real_runner:
        study.check_kernel()
    if jobs > 1 and real_runner:
        runner = run_in_a_process
    title = f"{dataset} / ablations / {sweep_name}"

    records, to_train = [], []
    for number, variant in enumerate(chosen, start=1):
        data_dir = target_dir / f"{variant.name}_data"
        run_dir = build / "runs" / dataset / "ablations" / sweep_name / variant.name
        parameters = expand_paths({**copy.deepcopy(dict(base_parameters)), **copy.deepcopy(variant.parameters)},
                                  dataset)  # a variant's own paths may name "{dataset}" too
        parameters.update(dataset=dataset, run_dir=paths.for_notebook(run_dir),
                          output_dir=paths.for_notebook(data_dir))
        check_parameters(parameters, declared)
        record = {"variant": variant.name, "group": variant.group, "status": None, "wall_s": 0.0,
                  "parameters": parameters, "data_dir": paths.for_notebook(data_dir), "html": None,
                  "summary": None, "error": None}
        records.append(record)
        label = f"[{number}/{len(chosen)}] {sweep_name}/{variant.name}"
        html_path = target_dir / f"{variant.name}.html"
        if variant.manifold and real_runner:
            _manifold_first(variant, base_parameters, parameters, dataset, root, label)
        inputs = input_fingerprint(parameters, root)
        if not force and is_done(data_dir, parameters, inputs):
            marker = read_json(data_dir / DONE_MARKER)
            record.update(status="reused", wall_s=marker.get("wall_s", 0.0),
                          summary=paths.for_notebook(data_dir / "summary.json"),
                          html=paths.for_notebook(html_path) if html_path.exists() else None)
            print(f"{label} ... reused ({marker.get('date', '?')})", flush=True)
            continue
        twin = None if force or not share else find_twin(sweep_name, parameters, inputs, dataset, reports_dir, declared)
        if twin is not None:
            html, ipynb = _copy_twin(twin, data_dir, variant.name)
            twin_marker = read_json(twin / DONE_MARKER)
            marker = {"trained_in": twin_marker["parameters"].get("run_dir"), **twin_marker, "sweep": sweep_name,
                      "variant": variant.name, "parameters": _canonical(parameters), "copied_from": paths.for_notebook(twin)}
            atomic.write_text(data_dir / DONE_MARKER, json.dumps(marker, indent=1, sort_keys=True) + "\n")
            html = render_variant_pages(sweep_name, dataset, reports_dir, [variant.name])[0]
            record.update(status="copied", wall_s=marker.get("wall_s", 0.0),
                          summary=paths.for_notebook(data_dir / "summary.json"),
                          html=paths.for_notebook(html) if html else None)
            result = study.NotebookResult(variant.name, "ok", float(marker.get("wall_s", 0.0)), marker.get("date", ""),
                                          parameters.get("profile", "sweep"), parameters, html=html, ipynb=ipynb,
                                          data_dir=data_dir)
            if html is not None:
                study.update_index(target_dir, title, result)
            print(f"{label} ... copied from {paths.for_notebook(twin)} (the same configuration)", flush=True)
            continue
        if force:
            clear_run_dir(run_dir)
        if prepare_run_dir(run_dir, parameters, inputs):
            label += " (resuming its checkpoint)"
        to_train.append((record, variant, data_dir, parameters, inputs, label))

    index_lock = threading.Lock()

    def train(job):
        record, variant, data_dir, parameters, inputs, label = job
        source_sha = _variant_source(sampler_py, scratch / "source" / f"{variant.name}.py")
        if jobs > 1:  # one progress line each, written whole: print's newline is a write of its own
            print(f"{label} ... started\n", end="", flush=True)
        result = runner(scratch / "source" / f"{variant.name}.py", parameters, paths,
                        profile=parameters.get("profile", "sweep"), label=None if jobs > 1 else label)
        if jobs > 1:
            print(f"{label} ... {result.status} in {result.wall_s:.1f} s\n", end="", flush=True)
        record["wall_s"] = round(result.wall_s, 1)
        if result.ok and (data_dir / "summary.json").is_file():
            marker = {"sweep": sweep_name, "variant": variant.name, "parameters": _canonical(parameters),
                      "inputs": _canonical(inputs), "trained_in": parameters["run_dir"],
                      "date": result.date, "wall_s": round(result.wall_s, 1), "notebook_sha256": source_sha}
            atomic.write_text(data_dir / DONE_MARKER, json.dumps(marker, indent=1, sort_keys=True) + "\n")
            # The full notebook-02 page gives way to the variant's light page (its numbers and card).
            page = render_variant_pages(sweep_name, dataset, reports_dir, [variant.name])[0]
            record.update(status="ok", summary=paths.for_notebook(data_dir / "summary.json"),
                          html=paths.for_notebook(page))
        else:
            record["status"] = "failed"
            record["error"] = result.message() if not result.ok else f"{variant.name}: no summary.json written"
        with index_lock:
            study.update_index(target_dir, title, result)

    if jobs > 1 and len(to_train) > 1:
        with concurrent.futures.ThreadPoolExecutor(max_workers=jobs) as pool:
            list(pool.map(train, to_train))
    else:
        for job in to_train:
            train(job)
    return records


def _manifold_first(variant, base_parameters, parameters, dataset, root, label):
    """Train (or find) the manifold of a Table 1 row that changes the manifold, with the recipe of
    the sweep's own manifold, before its samplers (:mod:`sweep_manifolds`)."""
    from motion_transition.study.sweep_manifolds import ensure_manifold, kept_manifold_path, restore_manifold

    base = expand_paths(dict(base_parameters), dataset).get("manifold_checkpoint")
    target = under_root(parameters["manifold_checkpoint"], root)
    kept = kept_manifold_path(dataset, variant.group, root or study.REPO_ROOT)
    if restore_manifold(kept, target):
        print(f"{label}: its manifold restored from {kept} (the row's committed manifold)", flush=True)
    elif not target.is_file():
        print(f"{label}: training its manifold ({variant.manifold}) in {target.parent} first ...", flush=True)
    ensure_manifold(under_root(base, root), variant.manifold, target, threads=parameters.get("threads") or None)


def keep_manifolds(sweep_name, dataset, root=None) -> dict:
    """Keep each finished manifold of the sweep's Table 1 rows (in the build folder) in the
    repository (:func:`sweep_manifolds.keep_manifold`), so that the row's later seeds train on the
    same manifold on a machine without it; ``{row: what happened}``."""
    from motion_transition.study.sweep_manifolds import keep_manifold, kept_manifold_path

    outcome = {}
    for variant in get_sweep(sweep_name):
        if not variant.manifold or variant.group in outcome:
            continue
        trained = under_root(expand_paths({"path": variant.parameters["manifold_checkpoint"]}, dataset)["path"], root)
        kept = kept_manifold_path(dataset, variant.group, root or study.REPO_ROOT)
        if not trained.is_file():
            outcome[variant.group] = f"not trained in {trained.parent}"
            continue
        try:
            outcome[variant.group] = f"kept in {kept} (sha256 {keep_manifold(trained, kept)[:12]}...)"
        except ValueError as err:
            outcome[variant.group] = f"not kept: {err}"
    return outcome


def failures(records):
    """The error messages of the failed records (empty if none failed)."""
    return [record["error"] for record in records if record["status"] == "failed"]
