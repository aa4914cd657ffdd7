"""Named run profiles of the study: which data set, where it lives, and how much compute.

A profile is plain data so that adding a knob is a one-line edit::

    PROFILES["tiny"]["common"]["batch_size"] = 32            # every notebook
    PROFILES["tiny"]["notebooks"]["02_sampler"]["lr"] = 1e-3  # one notebook

``common`` holds the parameters every notebook may receive; ``notebooks`` maps a notebook's
name (its file stem, ``"01_manifold"``) to overrides for that notebook only. A notebook
receives a parameter only if its ``parameters`` cell declares it (the runner,
:mod:`motion_transition.study`, drops and reports the others), so a key that only some
notebooks understand may live in ``common``.

Two parameters are not stored here because the runner owns them: ``profile`` (the profile's
name, set by :func:`notebook_parameters`) and ``output_dir`` (the notebook's data folder in
the reports, set by the runner).

Paths are relative to the repository root, which is the working directory of every notebook.
"""

import copy
import json

# Where each known data set lives by default, so that switching ``dataset`` alone (for
# instance ``--dataset synthetic`` under the full profile) does not leave a stale path behind.
DATA_PATHS = {
    "synthetic": "build/synthetic",
    "bandai-namco-2": "../shared/data/bandai-namco-2/data.zip",
    "lafan1": "lafan1.zip",
}

# The notebooks of the study, in run order. Listed here only to give each one an override
# slot; the runner runs whatever notebooks it finds, listed or not.
NOTEBOOKS = (
    "00_data",
    "01_manifold",
    "02_sampler",
    "03_evaluation",
    "04_ablation_z_target",
    "05_ablation_z_dt",
)

# Run folders and released checkpoints are per data set; "{dataset}" in a string value is
# replaced by the run's data set, so ``--dataset lafan1 --data lafan1.zip`` keeps its runs apart.
_RUNS = "build/runs/{dataset}"
_RELEASE = "checkpoints/{dataset}"

PROFILES = {
    # Minutes end to end on a laptop CPU: the synthetic data set and token training, enough to
    # exercise every cell and every figure, not to reproduce any number of the paper.
    "tiny": {
        "description": "synthetic data, token budgets: checks that the whole study runs (minutes)",
        "common": {"dataset": "synthetic", "data_path": DATA_PATHS["synthetic"], "seed": 0},
        "notebooks": {
            "00_data": {},
            "01_manifold": {"run_dir": f"{_RUNS}/manifold", "batch_size": 32, "stage1_iterations": 40,
                            "stage2_iterations": 20, "ss_epochs": 0.5, "warmup_epochs": 0.5, "lr": 1e-3,
                            "lr_final": 1e-4},
            "02_sampler": {"manifold_checkpoint": f"{_RUNS}/manifold/checkpoint.pt", "run_dir": f"{_RUNS}/sampler",
                           "batch_size": 4, "iterations": 10, "n_examples": 1, "n_samples": 2},
            "03_evaluation": {"sampler_checkpoint": f"{_RUNS}/sampler/inference.pt", "slow_factor": 10,
                              "slow_windows": 2, "timing_repeats": 2},
            "04_ablation_z_target": {"profile_budget": "tiny"},
            "05_ablation_z_dt": {"profile_budget": "tiny"},
        },
    },
    # The reproduction proper on the real data: the budgets of the committed runs (2 CPU cores;
    # see the README for what each costs). The released checkpoints let 02 and 03 run without
    # retraining the manifold, and 03 without retraining the sampler.
    "full": {
        "description": "Bandai-Namco-2, the budgets of the committed CPU runs",
        "common": {"dataset": "bandai-namco-2", "data_path": DATA_PATHS["bandai-namco-2"], "seed": 0},
        "notebooks": {
            "00_data": {},
            "01_manifold": {"run_dir": f"{_RUNS}/manifold", "batch_size": 256, "stage1_iterations": 700,
                            "stage2_iterations": 450, "ss_epochs": 2, "warmup_epochs": 2, "lr": 1e-3,
                            "lr_final": 1e-4, "max_minutes": 50, "release_checkpoint": f"{_RELEASE}/manifold.pt"},
            "02_sampler": {"manifold_checkpoint": f"{_RELEASE}/manifold.pt", "run_dir": f"{_RUNS}/sampler",
                           "batch_size": 32, "iterations": 2000, "max_minutes": 0.0, "checkpoint_every": 50,
                           "release_checkpoint": f"{_RELEASE}/sampler.pt"},
            "03_evaluation": {"sampler_checkpoint": f"{_RELEASE}/sampler.pt",
                              "inference_benchmark": "reports/{dataset}/bench_inference.json"},
            "04_ablation_z_target": {"profile_budget": "full"},
            "05_ablation_z_dt": {"profile_budget": "full"},
        },
    },
}

DEFAULT_PROFILE = "tiny"

# Set by the runner or by notebook_parameters, never taken from a profile.
RESERVED = ("profile", "output_dir")


def profile_names():
    """The names of the profiles, sorted."""
    return sorted(PROFILES)


def get_profile(name):
    """The profile called ``name``; a ``KeyError`` naming the known ones otherwise."""
    try:
        return PROFILES[name]
    except KeyError:
        raise KeyError(f"unknown profile {name!r}; known profiles: {', '.join(profile_names())}") from None


def notebook_parameters(profile, notebook, overrides=None):
    """The parameters that ``notebook`` gets under ``profile``, before the runner's own.

    Later layers win: the profile's ``common`` parameters, then its overrides for
    ``notebook`` (a file stem such as ``"01_manifold"``), then ``overrides`` (the command
    line). ``profile`` is added with the profile's name. When ``overrides`` switch the data
    set without giving ``data_path``, the new data set's default path from
    :data:`DATA_PATHS` is used; a data set with no default then needs an explicit path.

    Returns a new dict (deep-copied, so callers may mutate it) of JSON-serialisable values.
    """
    spec = get_profile(profile)
    overrides = dict(overrides or {})
    for key in RESERVED:
        if key in overrides:
            raise ValueError(f"parameter {key!r} is set by the runner and cannot be overridden")

    params = copy.deepcopy(spec.get("common", {}))
    params.update(copy.deepcopy(spec.get("notebooks", {}).get(notebook, {})))

    switched = "dataset" in overrides and overrides["dataset"] != params.get("dataset")
    if switched and "data_path" not in overrides:
        dataset = overrides["dataset"]
        if dataset not in DATA_PATHS:
            raise ValueError(
                f"no default data_path for dataset {dataset!r}; give one (--data PATH or -p data_path=...)"
            )
        params["data_path"] = DATA_PATHS[dataset]

    params.update(overrides)
    params = {k: v.replace("{dataset}", str(params.get("dataset"))) if isinstance(v, str) else v
              for k, v in params.items()}
    params["profile"] = profile
    _check_serialisable(params)
    return params


def _check_serialisable(params):
    """Fail early on values that could not be written to a notebook cell or the index."""
    try:
        json.dumps(params)
    except TypeError as error:
        raise TypeError(f"notebook parameters must be JSON-serialisable: {error}") from None
