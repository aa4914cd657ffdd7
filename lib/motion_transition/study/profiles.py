"""Named run profiles of the study: which data set, where it lives, and how much compute.

A profile is plain data so that adding a knob is a one-line edit::

    PROFILES["tiny"]["common"]["batch_size"] = 32            # every notebook
    PROFILES["tiny"]["notebooks"]["02_sampler"]["lr"] = 1e-3  # one notebook

``common`` holds the parameters every notebook may receive; ``notebooks`` maps a notebook's
name (its file stem, ``"01_manifold"``) to overrides for that notebook only. A notebook
receives a parameter only if its ``parameters`` cell declares it (the runner,
:mod:`motion_transition.study`, drops and reports the others), so a key that only some
notebooks understand may live in ``common``.

Three parameters are not stored here because the runner owns them: ``profile`` (the profile's
name, set by :func:`notebook_parameters`), ``output_dir`` (the notebook's data folder in
the reports, set by the runner) and ``reports_dir`` (the run's reports folder, given by the
runner to the notebooks that declare it: the sweeps publish their variants under it).

Paths are relative to the repository root, which is the working directory of every notebook.
"""

import copy
import json

# Where each known data set lives by default, so that switching ``dataset`` alone (for
# instance ``--dataset synthetic`` under the full profile) does not leave a stale path behind.
DATA_PATHS = {
    "synthetic": "{build}/synthetic",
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
    "06_training_speed",
    "07_size_sweep",
    "08_paper_tables",
    "09_planted_feet",
)

# Run folders and released checkpoints are per data set; "{dataset}" in a string value is
# replaced by the run's data set, so ``--dataset lafan1 --data lafan1.zip`` keeps its runs apart,
# and "{build}" by the build folder (:func:`motion_transition.util.repository.build_dir`).
_RUNS = "{build}/runs/{dataset}"
_RELEASE = "checkpoints/{dataset}"

# The training knobs whose default in a notebook's parameters cell is a budget or a path, not a
# recipe: there the cell holds the tiny profile's value (token training on the synthetic set)
# and the other profiles set their own. Every other parameter that names a field of a config
# dataclass must default to that field's value (tests/test_defaults.py), so that a recipe
# default is typed once, in models/model.py or training/config.py.
BUDGET_KNOBS = frozenset({"run_dir", "manifold_checkpoint", "batch_size", "iterations", "stage1_iterations",
                          "stage2_iterations", "ss_epochs", "warmup_epochs", "lr", "lr_final", "max_minutes",
                          "checkpoint_every"})

# The fast training configuration on a CPU (benchmarks/bench_train.py measures it against the
# reference: float32, one thread, batch 32): both cores for one run, batch 256, bfloat16 products
# where the CPU has them natively, the fused sampler step.
_FAST_CPU = {"batch_size": 256, "threads": 2, "precision": "auto", "fused_step": True, "device": "cpu"}
# The sampler's learning rate is the paper's 1e-3 at batch 32, scaled by sqrt(batch / 32).
_BATCH_RULE = {"lr_batch_rule": "sqrt", "lr_reference_batch": 32}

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
                            "lr_final": 1e-4, "max_minutes": 0.0,   # budgets in iterations, not minutes
                            # released like the real ones, so that CI draws 01 and 02 again from them
                            "release_checkpoint": f"{_RUNS}/release/manifold.pt"},
            "02_sampler": {"manifold_checkpoint": f"{_RUNS}/manifold/checkpoint.pt", "run_dir": f"{_RUNS}/sampler",
                           "batch_size": 4, "iterations": 10, "max_minutes": 0.0, "n_examples": 1, "n_samples": 2,
                           "release_checkpoint": f"{_RUNS}/release/sampler.pt"},
            "03_evaluation": {"sampler_checkpoint": f"{_RUNS}/sampler/inference.pt", "slow_factor": 10,
                              "slow_windows": 2, "timing_repeats": 2},
            "04_ablation_z_target": {"profile_budget": "tiny"},
            "05_ablation_z_dt": {"profile_budget": "tiny"},
            "07_size_sweep": {"profile_budget": "tiny"},
            "08_paper_tables": {"profile_budget": "tiny"},
            "09_planted_feet": {"profile_budget": "tiny"},
            "06_training_speed": {"manifold_checkpoint": f"{_RUNS}/manifold/checkpoint.pt",
                                  "run_root": f"{_RUNS}/speed", "minutes_per_run": 0.05,
                                  "reference": {"batch_size": 4, "threads": 1, "precision": "float32",
                                                "fused_step": False, "lr_batch_rule": "none"},
                                  "fast": {"batch_size": 8, "threads": 1, "precision": "auto", "fused_step": True,
                                           "lr_batch_rule": "sqrt", "lr_reference_batch": 4},
                                  "batch_sizes": [8], "learning_rate_rules": ["none", "sqrt"]},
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
            # With mirroring an epoch of Bandai-Namco-2 is 155 iterations at batch 256: stage 1 (12.9
            # epochs) holds the paper's k = 5 epochs of teacher forcing and 5 of ramp; stage 2's
            # warm-up is cut from the paper's 10 epochs to 3 to fit its 6.4; the learning rate is
            # 1e-3 -> 1e-4 (the paper's 1e-4 -> 1e-5 over 50,000 iterations, raised for a run 25x
            # shorter). About 45 min on 2 cores.
            "01_manifold": {"run_dir": f"{_RUNS}/manifold", "stage1_iterations": 2000,
                            "stage2_iterations": 1000, "ss_epochs": 5, "warmup_epochs": 3, "lr": 1e-3,
                            "lr_final": 1e-4, "max_minutes": 0.0, "release_checkpoint": f"{_RELEASE}/manifold.pt",
                            **{k: v for k, v in _FAST_CPU.items() if k != "fused_step"}},
            # Batch 128, not 256: in notebook 06 (9 min per run) batch 128 reached the loss of
            # batch 32 within 2 % per wall-clock minute while drawing twice its samples, while
            # batch 256 stayed 11 % above. 2,659 iterations (0.89 % of the paper's 300,000, 3.5 %
            # of its sample count at batch 32): the released run, 1,600 eager iterations (67 min)
            # continued with the compiled step for a 45-minute budget (1,059 more). At that run's
            # 2.2-2.5 s an iteration on 2 cores, about 105 min from scratch: with the manifold's
            # 40 min, within the 2.5 h in which a user should be able to retrain the headline model.
            "02_sampler": {"manifold_checkpoint": f"{_RELEASE}/manifold.pt", "run_dir": f"{_RUNS}/sampler",
                           "iterations": 2659, "max_minutes": 0.0, "checkpoint_every": 25,
                           "release_checkpoint": f"{_RELEASE}/sampler.pt", **_FAST_CPU, "batch_size": 128,
                           "compile_step": True, **_BATCH_RULE},
            "03_evaluation": {"sampler_checkpoint": f"{_RELEASE}/sampler.pt",
                              "inference_benchmark": "reports/{dataset}/bench_inference.json"},
            "04_ablation_z_target": {"profile_budget": "full"},
            "05_ablation_z_dt": {"profile_budget": "full"},
            "07_size_sweep": {"profile_budget": "full"},
            "08_paper_tables": {"profile_budget": "full"},
            "09_planted_feet": {"profile_budget": "full"},
            # 9 min per run: the reference, and the fast settings at batch 32, 128 and 256 with the
            # square-root rule (at 3 min per run the linear rule was the worst of the three).
            "06_training_speed": {"manifold_checkpoint": f"{_RELEASE}/manifold.pt", "run_root": f"{_RUNS}/speed",
                                  "minutes_per_run": 9.0, "bench_json": "reports/bench_train.json",
                                  "batch_sizes": [32, 128, 256], "learning_rate_rules": ["sqrt"],
                                  "fast": {k: v for k, v in {**_FAST_CPU, **_BATCH_RULE}.items() if k != "device"}},
        },
    },
}

# The paper's own schedule on one CUDA GPU (bfloat16 products where the GPU has them): stage 1
# of the manifold over the paper's 50,000-iteration learning-rate horizon (1e-4 -> 1e-5, k = 5
# epochs of teacher forcing and 5 of ramp, a 10-epoch stage-2 warm-up), then 300,000 sampler
# iterations at batch 32 and the paper's 1e-3. Stage 2's length is not given in the paper; 25,000
# iterations is this study's choice. The same notebooks run it; under torchrun the training
# command (README) runs it data-parallel instead.
_GPU = {"device": "cuda", "precision": "auto", "threads": 0, "batch_size": 32}
# The data-set cache follows the build folder in the notebooks that read the data themselves.
for _profile in PROFILES.values():
    for _name in ("00_data", "01_manifold", "02_sampler", "03_evaluation", "06_training_speed"):
        _profile["notebooks"].setdefault(_name, {}).setdefault("cache_dir", "{build}/cache")

PROFILES["gpu"] = copy.deepcopy(PROFILES["full"])
PROFILES["gpu"]["description"] = "Bandai-Namco-2, the paper's full schedule on a CUDA GPU"
PROFILES["gpu"]["notebooks"]["01_manifold"].update(
    stage1_iterations=50_000, stage2_iterations=25_000, ss_epochs=5, warmup_epochs=10, lr=1e-4, lr_final=1e-5,
    run_dir=f"{_RUNS}/gpu/manifold", release_checkpoint=f"{_RELEASE}/gpu/manifold.pt", **_GPU)
PROFILES["gpu"]["notebooks"]["02_sampler"].update(
    iterations=300_000, lr_batch_rule="none", checkpoint_every=1000, run_dir=f"{_RUNS}/gpu/sampler",
    compile_step=False,  # measured on these CPUs only; on CUDA it is untested here
    manifold_checkpoint=f"{_RELEASE}/gpu/manifold.pt", release_checkpoint=f"{_RELEASE}/gpu/sampler.pt", **_GPU)
PROFILES["gpu"]["notebooks"]["03_evaluation"]["sampler_checkpoint"] = f"{_RELEASE}/gpu/sampler.pt"

# The held-out-content study (datasets.HELDOUT_CONTENT): the full profile's manifold, sampler
# and evaluation trained without three whole content classes and scored on them, in their own
# run folders, checkpoints and reports folder (reports/<dataset>-heldout-content/).
PROFILES["heldout"] = copy.deepcopy(PROFILES["full"])
PROFILES["heldout"]["description"] = ("Bandai-Namco-2 without three content classes (run, walk-turn-left, "
                                      "wave-both-hands), scored on them; run it with --notebooks 01,02,03")
_HELD = "heldout-content"
PROFILES["heldout"]["common"]["split"] = _HELD
# No 00_data: it describes the whole data set and its standard split, which the headline study's
# report already shows (run under this profile it would be published as the held-out one's).
PROFILES["heldout"]["notebooks"] = {name: PROFILES["heldout"]["notebooks"][name] for name in
                                    ("01_manifold", "02_sampler", "03_evaluation")}
PROFILES["heldout"]["notebooks"]["01_manifold"].update(run_dir=f"{_RUNS}/{_HELD}/manifold",
                                                       release_checkpoint=f"{_RELEASE}/{_HELD}/manifold.pt")
PROFILES["heldout"]["notebooks"]["02_sampler"].update(iterations=1600,   # its released run
                                                      manifold_checkpoint=f"{_RELEASE}/{_HELD}/manifold.pt",
                                                      run_dir=f"{_RUNS}/{_HELD}/sampler",
                                                      release_checkpoint=f"{_RELEASE}/{_HELD}/sampler.pt")
PROFILES["heldout"]["notebooks"]["03_evaluation"].update(sampler_checkpoint=f"{_RELEASE}/{_HELD}/sampler.pt",
                                                         inference_benchmark="")

# The real-time default (issue 36): the released sampler's recipe and iterations at LSTM 512,
# encoders 256 -> 128 and a z_dt of 128 dims (study.sweep_variants.scaled_sizes(512): the paper's
# widths halved, the LSTM reading a quarter of its weights a frame), on the released manifold.
# Its reports go to reports/<dataset>-realtime/ ("report_suffix") beside the reproduction's; the
# paper-size pair stays the reproduction. Run: --profile realtime (02, then 03).
PROFILES["realtime"] = copy.deepcopy(PROFILES["full"])
PROFILES["realtime"]["description"] = ("Bandai-Namco-2, the released recipe at LSTM 512: the real-time default "
                                       "beside the paper-size reproduction")
PROFILES["realtime"]["report_suffix"] = "realtime"
PROFILES["realtime"]["notebooks"] = {name: PROFILES["realtime"]["notebooks"][name] for name in
                                     ("02_sampler", "03_evaluation")}
PROFILES["realtime"]["notebooks"]["02_sampler"].update(
    lstm_size=512, encoder_hidden=256, encoding_size=128, time_embedding_size=128,
    run_dir=f"{_RUNS}/realtime/sampler", release_checkpoint=f"{_RELEASE}/realtime/sampler.pt",
    committed_dir="reports/{dataset}-realtime/02_sampler_data")
PROFILES["realtime"]["notebooks"]["03_evaluation"].update(
    sampler_checkpoint=f"{_RELEASE}/realtime/sampler.pt",
    inference_benchmark="reports/{dataset}-realtime/bench_inference.json",
    committed_dir="reports/{dataset}-realtime/03_evaluation_data")

# Fine-tuning from the released Bandai-Namco-2 weights (issue 38; TrainConfig.init_checkpoint,
# training/finetune.py): the manifold, then the sampler on the fine-tuned manifold, each from its
# release, 15 minutes each at most (2 CPU cores, the full profile's speed settings) and capped in
# iterations, with the released statistics kept. The data set is any BVH files of the
# Bandai-Namco-2 skeleton (dataset "bvh"; --data FOLDER_OR_ZIP for your own, whose reports then
# land in reports/bvh/, apart from the headline's); by default the Bandai-Namco-2 zip itself, read
# as such files. Literal release paths: "{dataset}" would name checkpoints/bvh/. Nothing exported
# (release_checkpoint ""), so the released weights are never written over.
#
# 01_manifold and 02_sampler declare and pass on the two parameters of FINETUNE_NOTEBOOK_PARAMETERS
# (the runner drops a parameter a notebook does not declare, so without them the profile would
# silently train from scratch); tests/test_finetune.py checks that the profile is offered exactly
# when both notebooks declare them.
FINETUNE_NOTEBOOK_PARAMETERS = {"01_manifold": ("init_checkpoint", "finetune_statistics"),
                                "02_sampler": ("init_checkpoint", "finetune_statistics")}
_FT_RUNS = f"{_RUNS}/finetune"
_BANDAI_RELEASE = "checkpoints/bandai-namco-2"
FINETUNE_PROFILE = copy.deepcopy(PROFILES["full"])
FINETUNE_PROFILE["description"] = ("your own BVH files of the Bandai-Namco-2 skeleton: the released manifold and "
                                   "sampler fine-tuned on them, 15 minutes each; --data FOLDER_OR_ZIP")
FINETUNE_PROFILE["common"].update(dataset="bvh", data_path=DATA_PATHS["bandai-namco-2"])
FINETUNE_PROFILE["notebooks"] = {name: FINETUNE_PROFILE["notebooks"][name] for name in
                                 ("00_data", "01_manifold", "02_sampler", "03_evaluation")}
# Scheduled sampling at 1 from the first step (where the released run ended), a short stage 1
# and a stage 2 (foot and bone terms) warming up over an epoch, at a tenth of the full profile's
# rates: 900 iterations, about 15 minutes on 2 cores.
FINETUNE_PROFILE["notebooks"]["01_manifold"].update(
    run_dir=f"{_FT_RUNS}/manifold", init_checkpoint=f"{_BANDAI_RELEASE}/manifold.pt", finetune_statistics="keep",
    stage1_iterations=300, stage2_iterations=600, ss_epochs=0, warmup_epochs=1, lr=1e-4, lr_final=1e-5,
    max_minutes=15.0, release_checkpoint="")
# At 2.2-2.5 s an iteration, 400 fill the 15 minutes; the rate a quarter of the released run's
# (2.5e-4 x sqrt(128 / 32) = 5e-4 against 2e-3).
FINETUNE_PROFILE["notebooks"]["02_sampler"].update(
    run_dir=f"{_FT_RUNS}/sampler", init_checkpoint=f"{_BANDAI_RELEASE}/sampler.pt", finetune_statistics="keep",
    manifold_checkpoint=f"{_FT_RUNS}/manifold/checkpoint.pt", iterations=400, lr=2.5e-4, max_minutes=15.0,
    release_checkpoint="")
FINETUNE_PROFILE["notebooks"]["03_evaluation"].update(sampler_checkpoint=f"{_FT_RUNS}/sampler/inference.pt",
                                                      inference_benchmark="")
PROFILES["finetune"] = FINETUNE_PROFILE

# The same fine-tune from the held-out-content pair (trained without run, walk-turn-left and
# wave-both-hands): what study.finetune_data measures, giving it a few clips of those classes as
# a user would give their own motion. Its run folders follow --build-dir, one per measured point.
PROFILES["finetune-heldout"] = copy.deepcopy(FINETUNE_PROFILE)
PROFILES["finetune-heldout"]["description"] = ("the held-out-content pair fine-tuned on BVH files of the "
                                               "classes it never saw (study.finetune_data)")
PROFILES["finetune-heldout"]["notebooks"]["01_manifold"]["init_checkpoint"] = f"{_BANDAI_RELEASE}/{_HELD}/manifold.pt"
PROFILES["finetune-heldout"]["notebooks"]["02_sampler"]["init_checkpoint"] = f"{_BANDAI_RELEASE}/{_HELD}/sampler.pt"

DEFAULT_PROFILE = "tiny"

# The runner's schema beyond the types of the parameters cells' defaults (which
# :func:`motion_transition.study.notebooks.parameter_mismatch` checks): the parameters of any
# notebook for which zero or less is no run, and those whose 0 means "none" or "off". The
# command line's values are checked against both before any notebook runs. The training knobs
# among them follow training/config.py's POSITIVE_FIELDS and NON_NEGATIVE_FIELDS
# (tests/test_run_safety.py); this module stays free of torch, so they are listed here.
POSITIVE_PARAMETERS = frozenset({
    "batch_size", "iterations", "stage1_iterations", "checkpoint_every", "lr", "lr_reference_batch",
    "min_transition", "max_transition", "latent_size", "experts", "lstm_size", "encoder_hidden", "encoding_size",
    "time_embedding_size", "context_frames", "n_samples", "slow_windows", "inference_batch",
    "eval_sequence_length", "minutes_per_run", "budget_ms",
})
NON_NEGATIVE_PARAMETERS = frozenset({
    "seed", "stage2_iterations", "ss_epochs", "warmup_epochs", "lr_final", "stage2_lr", "max_minutes", "threads",
    "kl_weight", "kl_free_bits", "kl_warmup_epochs", "target_noise_std", "t_zero", "time_embedding_clamp",
    "n_examples", "slow_factor", "evaluation_threads", "latency_rounds", "timing_repeats", "foot_lock_frames",
    "sampler_foot_weight",
})

# Set by the runner or by notebook_parameters, never taken from a profile.
RESERVED = ("profile", "output_dir", "reports_dir")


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
    params = expand_paths(params, params.get("dataset"))
    params["profile"] = profile
    _check_serialisable(params)
    return params


def default_data_path(dataset: str) -> str | None:
    """Where ``dataset`` lives by default (:data:`DATA_PATHS`, "{build}" expanded); None when
    it has no default."""
    path = DATA_PATHS.get(dataset)
    return None if path is None else expand_paths({"data_path": path}, dataset)["data_path"]


def expand_paths(params: dict, dataset) -> dict:
    """``params`` with "{dataset}" in its string values replaced by ``dataset`` and "{build}"
    by the build folder."""
    from motion_transition.util.repository import build_dir

    return {k: v.replace("{dataset}", str(dataset)).replace("{build}", build_dir()) if isinstance(v, str) else v
            for k, v in params.items()}


def _check_serialisable(params):
    """Fail early on values that could not be written to a notebook cell or the index."""
    try:
        json.dumps(params)
    except TypeError as error:
        raise TypeError(f"notebook parameters must be JSON-serialisable: {error}") from None


def parameter_out_of_range(name, value) -> str | None:
    """What the number ``value`` of the parameter ``name`` should have been by
    :data:`POSITIVE_PARAMETERS` and :data:`NON_NEGATIVE_PARAMETERS` ("a positive number"), or
    None when it is in range or not a number."""
    if isinstance(value, bool) or not isinstance(value, (int, float)):
        return None
    if name in POSITIVE_PARAMETERS and value <= 0:
        return "a positive number"
    if name in NON_NEGATIVE_PARAMETERS and value < 0:
        return "a number >= 0"
    return None
