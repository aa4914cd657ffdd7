"""What a sweep is: its variants (each a set of parameters for ``notebooks/02_sampler.py``), the
sizes a profile runs them at, and the budgets (:data:`SWEEP_PROFILES`). Running them is
:mod:`motion_transition.study.sweeps`; what they say, :mod:`motion_transition.study.sweep_results`.
"""

from __future__ import annotations

import re
from dataclasses import dataclass, field

from motion_transition.models.model import SamplerConfig
from motion_transition.study.profiles import PROFILES

SEED_SUFFIX = re.compile(r"-s(\d+)$")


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
    # ManifoldConfig fields of a manifold of the variant's own, trained first with the recipe of
    # the one it replaces (study.sweep_manifolds) into its ``manifold_checkpoint``; {}: none.
    manifold: dict = field(default_factory=dict)

    @property
    def group(self):
        return group_of(self.name)


def group_of(name):
    """The variant's name without its ``-s<k>`` seed suffix."""
    return SEED_SUFFIX.sub("", name)


def _noise(target_noise=SamplerConfig.target_noise, std=SamplerConfig.target_noise_std, t_zero=SamplerConfig.t_zero,
           t_period=SamplerConfig.t_period, decay=SamplerConfig.noise_decay):
    """Every z_target knob, so that a variant does not depend on the base parameters."""
    return {"target_noise": target_noise, "target_noise_std": std, "t_zero": t_zero, "t_period": t_period,
            "noise_decay": decay}


def _embedding(on=SamplerConfig.time_embedding, size=SamplerConfig.time_embedding_size, clamp=SamplerConfig.time_embedding_clamp):
    """Every z_dt knob."""
    return {"time_embedding": on, "time_embedding_size": size, "time_embedding_clamp": clamp}


def _seeded(group: str, parameters: dict, description: str, seeds=(0, 1, 2), manifold=None) -> tuple:
    """The variants ``<group>-s<k>``: one configuration under each seed."""
    return tuple(Variant(f"{group}-s{k}", {**parameters, "seed": k}, f"{description} (seed {k})", dict(manifold or {}))
                 for k in seeds)


def _replicated(variant: Variant, seeds=(1, 2)) -> tuple:
    """Seeds ``1..`` of a one-seed variant (itself seed 0 under its bare name): a lead picked on
    seed 0 is confirmed, or not, on seeds it was not picked from."""
    return tuple(Variant(f"{variant.name}-s{k}", {**variant.parameters, "seed": k}, f"{variant.description} (seed {k})")
                 for k in seeds)


PAPER_NOISE = "the paper's schedule: std 0.5, no noise within 5 frames of the target, full noise from 30"
PAPER_EMBEDDING = "the paper's sinusoid, d = 256, with dt clamped at 30 frames (the longest trained transition)"

_CONSTANT = Variant("constant", _noise(decay=False), "noise of std 0.5 at every dt, even at the target (λ = 1)")
_T_PERIOD_15 = Variant("t_period=15", _noise(t_period=15.0), "full noise only from 15 frames away (a shorter ramp)")
_STD_QUARTER = Variant("std=0.25", _noise(std=0.25), "half the paper's noise")
_STD_ONE = Variant("std=1.0", _noise(std=1.0), "twice the paper's noise (std 1, which is also 'variance 1')")

Z_TARGET_VARIANTS = (
    *_seeded("paper", _noise(), PAPER_NOISE),
    *_seeded("none", _noise(target_noise=False), "no target noise at all"),
    _CONSTANT,
    Variant("t_zero=0", _noise(t_zero=0.0), "noise fades to zero only at the target itself"),
    Variant("t_zero=10", _noise(t_zero=10.0), "the last 10 frames are noise-free"),
    _T_PERIOD_15,
    Variant("t_period=60", _noise(t_period=60.0), "a longer ramp: never full noise inside the 5-30 training range"),
    _STD_QUARTER,
    _STD_ONE,
    # Replication seeds of the leads a reader of the paper would most want settled: the decay,
    # the ramp and the noise level. t_zero=0/10 and t_period=60 stay at one seed (leads): their
    # seed-0 differences were the smallest of the sweep.
    *_replicated(_CONSTANT), *_replicated(_T_PERIOD_15), *_replicated(_STD_ONE), *_replicated(_STD_QUARTER),
)

_D_QUARTER = Variant("d=64", _embedding(size=64), "a quarter of the sinusoid: only the first quarter of the encoding dims get it")
_CLAMP_HALF = Variant("clamp=15", _embedding(clamp=15.0), "dt clamped at 15 frames: the embedding stops counting halfway "
                      "through the trained 5-30 range")

Z_DT_VARIANTS = (
    *_seeded("paper", _embedding(), PAPER_EMBEDDING),
    *_seeded("none", _embedding(on=False), "no time-to-arrival embedding: the sampler must infer dt itself"),
    _D_QUARTER,
    Variant("d=128", _embedding(size=128), "half of the sinusoid: only the first half of the encoding dims get it"),
    Variant("clamp=0", _embedding(clamp=0.0), "no clamp: long transitions get embeddings never seen in training"),
    _CLAMP_HALF,
    Variant("clamp=45", _embedding(clamp=45.0), "dt clamped at 45 frames, beyond the trained 30"),
    # Replication seeds: the embedding's size and the clamp inside the trained range. clamp=0 and
    # clamp=45 are bit-equal at this budget (training never reaches dt 46), so seeds would repeat
    # a known answer; d=128 stays a one-seed lead.
    *_replicated(_D_QUARTER), *_replicated(_CLAMP_HALF),
)


def scaled_sizes(lstm_size: int, time_embedding_size: int = SamplerConfig.time_embedding_size):
    """The sampler at another LSTM width with its encoders (and the encoding that ``z_dt`` and
    ``z_target`` are added to) scaled alike; the decoder keeps the paper's widths.
    ``time_embedding_size``: the ``z_dt`` size at the paper's width, scaled alike."""
    scale = lstm_size / SamplerConfig.lstm_size
    return {"lstm_size": lstm_size, "encoder_hidden": int(SamplerConfig.encoder_hidden * scale),
            "encoding_size": int(SamplerConfig.encoding_size * scale),
            "time_embedding_size": int(time_embedding_size * scale)}


PAPER_SIZE = "the paper's sampler: LSTM 1024, encoders 512 -> 256"

LSTM_SIZE_VARIANTS = (
    *_seeded("paper", {**_noise(), **_embedding()}, PAPER_SIZE, seeds=(0, 1)),
    Variant("lstm=512", scaled_sizes(512), "LSTM 512, encoders 256 -> 128, z_dt of 128 dims: a quarter of the LSTM's products"),
    Variant("lstm=256", scaled_sizes(256), "LSTM 256, encoders 128 -> 64, z_dt of 64 dims: a sixteenth"),
    # Seeds 1 and 2 of the smaller sizes, so that the frontier has a spread at each size; those of
    # LSTM 512 are the z_target sweep's paper-s1 and paper-s2 (the same configuration), copied.
    *(Variant(f"lstm={size}-s{seed}", {**sizes, "seed": seed},
              f"LSTM {size}, encoders {sizes['encoder_hidden']} -> {sizes['encoding_size']}, "
              f"z_dt of {sizes['time_embedding_size']} dims (seed {seed})")
      for size, sizes in ((512, scaled_sizes(512)), (256, scaled_sizes(256))) for seed in (1, 2)),
)

# The rows of the paper's Table 1 that are configurations of the sampler (spec section 5): the
# method against RTN (Harvey et al. 2020, retrained as the paper did; its adversarial terms left
# out) and RTN with the method's foot-skating loss. RTN and the method are the headline pair,
# five seeds each; the method is the group ``paper`` as in every sweep, and its seeds 0-2 are the
# z_target sweep's paper-s0..s2 (the same configuration, copied). The manifold variants (auto-encoder, no hip condition, full body,
# rotation-based legs) each need a manifold of their own first: trained once, with the released
# manifold's recipe and budget, into build/runs/<dataset>/manifolds/<row>/, its three samplers on it.
METHOD = {**_noise(), **_embedding()}
RTN = {**METHOD, "next_frame": "direct", "sampler_foot_loss": False}


def manifold_row(group: str, manifold: dict, description: str, seeds=(0, 1, 2)) -> tuple:
    """The method's sampler on a manifold variant of its own (``ManifoldConfig`` fields
    ``manifold``), one variant per seed, all on the one manifold."""
    checkpoint = "{build}/runs/{dataset}/manifolds/" + group + "/checkpoint.pt"
    return _seeded(group, {**METHOD, "manifold_checkpoint": checkpoint}, description, seeds, manifold)


PAPER_TABLE_VARIANTS = (
    *_seeded("paper", METHOD, "the paper's method: the sampler driving the frozen manifold", seeds=range(5)),
    *_seeded("rtn", RTN, "RTN: the decoder predicts the next frame itself (legs by FK), no foot loss", seeds=range(5)),
    *_seeded("rtn_skate", {**RTN, "sampler_foot_loss": True}, "RTN with the method's foot-skating loss (0.5 L_foot)",
             seeds=range(3)),
    *manifold_row("ae", {"variational": False}, "the method on an auto-encoder manifold (z = mu, no KL)"),
    *manifold_row("no_hip", {"hip_condition": False}, "the method on a VAE manifold without the hip condition"),
    *manifold_row("full_body", {"body": "full"},
                  "the method on a full-body manifold (Table 2): the sampler chooses z and the hip only"),
    *manifold_row("rotation_legs", {"lower_body": "rotations"},
                  "the method on a rotation-based lower body (no p_L, v_L: the legs by forward kinematics)"),
)

# Issue 35's model fixes for a standing character's drifting feet, each against the method's
# five seeds (copied: the z_target sweep's paper-s0..s2 and the paper_tables sweep's paper-s3,
# -s4; the last two, whose weights are kept, scored by content too): the sampler's foot term on
# the feet that forward kinematics of its rotations draws, where the paper's term holds the
# predicted positions still (on the released pair's standing windows the drawn toes travel 2.6x
# as far).
PLANTED_FEET_VARIANTS = (
    *_seeded("paper", METHOD, "the paper's method: L_foot on the predicted positions, |v_L + v_h|", seeds=range(5)),
    *_seeded("foot=rotations", {**METHOD, "sampler_foot_term": "rotations"},
             "L_foot on the feet forward kinematics of the predicted rotations draws"),
    # The second fix: the same term at ten times the paper's weight ([open]; in SI units the foot
    # term is about 1.5 % of the loss, and raising every position term at once, loss_units "cm",
    # raised the skate, so only L_foot is raised here).
    *_seeded("foot=rotations_x10", {**METHOD, "sampler_foot_term": "rotations", "sampler_foot_weight": 5.0},
             "L_foot on the drawn feet at 10x the paper's weight (5.0 for 0.5)"),
)

SWEEPS = {"z_target": Z_TARGET_VARIANTS, "z_dt": Z_DT_VARIANTS, "lstm_size": LSTM_SIZE_VARIANTS,
          "paper_tables": PAPER_TABLE_VARIANTS, "planted_feet": PLANTED_FEET_VARIANTS}


def at_scale(variant: Variant, lstm_size: int) -> Variant:
    """``variant`` on a sampler of LSTM width ``lstm_size``, encoders and encoding scaled alike
    (:func:`scaled_sizes`). A variant that sets the ``z_dt`` size keeps its fraction of the encoding,
    and its name says the size that runs: ``d=64`` of the paper's 256 dims is ``d=32`` of 128."""
    if lstm_size == SamplerConfig.lstm_size:
        return variant
    sizes = scaled_sizes(lstm_size, variant.parameters.get("time_embedding_size", SamplerConfig.time_embedding_size))
    parameters = {**variant.parameters, **sizes}
    name = variant.name
    if "time_embedding_size" in variant.parameters:
        name = re.sub(r"^d=\d+", f"d={sizes['time_embedding_size']}", name)
    description = (f"{variant.description} [LSTM {lstm_size}, encoders {sizes['encoder_hidden']} -> "
                   f"{sizes['encoding_size']}]")
    return Variant(name, parameters, description, variant.manifold)


def _check(variant: Variant, tag: str, parameters: dict, what: str) -> Variant:
    """``variant`` with ``parameters`` changed, named ``<group>@<tag>-s<k>``."""
    seed = SEED_SUFFIX.search(variant.name)
    suffix = f"-s{seed.group(1)}" if seed else ""
    return Variant(f"{variant.group}@{tag}{suffix}", {**variant.parameters, **parameters},
                   f"{variant.description} [{what}]")


def paper_size_check(variant: Variant) -> Variant:
    """``variant`` at the paper's size, named ``<group>@1024-s<k>``: the check that a sweep run at
    a smaller scale draws the conclusions the paper-size sampler would."""
    return _check(variant, str(SamplerConfig.lstm_size), {},
                  f"the paper's size, LSTM {SamplerConfig.lstm_size}: the scale check")


HELDOUT_TAG = "heldout"


def heldout_check(variant: Variant) -> Variant:
    """``variant`` trained without the held-out content classes and scored on them
    (``datasets.HELDOUT_CONTENT``), on the split and released manifold of the ``heldout`` study
    profile (a manifold that never saw them either), named ``<group>@heldout-s<k>``: whether an
    effect holds on motion unlike the training clips. Its test windows are other windows than
    the sweep's, so it is compared only with the paper's setting under the same split."""
    heldout = PROFILES["heldout"]
    return _check(variant, HELDOUT_TAG,
                  {"split": heldout["common"]["split"],
                   "manifold_checkpoint": heldout["notebooks"]["02_sampler"]["manifold_checkpoint"]},
                  "trained without three content classes and scored on them: the held-out-content check")


# The budgets of a sweep: parameters of 02_sampler common to all variants ("{dataset}" is
# replaced by the data set), the variants run by default (None: all of them), the LSTM width
# each sweep runs at ("scale"; absent: the paper's), the variants also run at the paper's size
# as the check of a scaled sweep ("paper_size_checks"), those also trained and scored on the
# held-out-content split ("heldout_checks") and how many variants train at once ("jobs", each
# with ``threads`` torch threads: at the sweeps' LSTM 512 and batch 128, two one-thread runs
# side by side train 1.54x the sample-frames per second of one two-thread run,
# ``benchmarks/bench_train.py --sweep z_target`` on the 2-core VM). A variant's report shows
# no animation (``n_examples`` 0: one is ~1.6 MB of HTML), so a sweep of ~25 stays near 15 MB.
_SWEEP_RECIPE = {"lr_batch_rule": "sqrt", "lr_reference_batch": 32, "fused_step": True, "precision": "auto",
                 "device": "cpu", "compile_step": False}
SWEEP_PROFILES = {
    "tiny": {
        "description": "synthetic data, 10 iterations of batch 4 per variant: checks that a sweep runs (~1 min a variant)",
        "dataset": "synthetic",
        "scale": {"z_target": 512, "z_dt": 512, "paper_tables": 512, "planted_feet": 512},
        "jobs": 2,
        "parameters": {"manifold_checkpoint": "{build}/runs/{dataset}/manifold/checkpoint.pt", "cache_dir": "{build}/cache",
                       "iterations": 10, "threads": 1, "evaluation_threads": 1,
                       "batch_size": 4, "durations": [5, 15, 45], "max_minutes": 0.0, "checkpoint_every": 10, "evaluate": True,
                       "robustness": True, "release_checkpoint": "", "n_examples": 0, "n_samples": 2, "seed": 0},
        "variants": {"z_target": ["paper-s0", "none-s0"], "z_dt": ["paper-s0", "none-s0"],
                     "lstm_size": ["paper-s0", "lstm=256"], "paper_tables": ["paper-s0", "rtn-s0"],
                     "planted_feet": ["paper-s0", "foot=rotations-s0"]},
    },
    # The recipe of the full profile's sampler (batch 128, the square-root learning-rate rule,
    # the fused step; not compiled: its gain was not measurable in the released run, and each
    # variant would pay 1.5 min of compilation), two variants at a time on one thread each. The
    # z_target and z_dt sweeps run at LSTM 512: the paper-size sampler was still improving after
    # 2,659 iterations (112 min), which the sweeps' 26 trainings cannot afford; the paper's and
    # the no-noise / no-embedding settings also run at the paper's size, as the check. The
    # budget, 2,000 iterations (0.67 % of the paper's 300,000; each variant's minutes are in its
    # summary.json, the range in the README), is where the LSTM-512 paper setting beats Interpolation on L2P at 5, 15, 30 and 45
    # frames over its three seeds, its loss near a plateau but not at one (the figures: notebook
    # 04, "Is the budget enough?", and the README).
    "full": {
        "description": ("Bandai-Namco-2, the full sampler recipe at LSTM 512 (paper-size checks of the key variants), "
                        "two variants at a time"),
        "dataset": "bandai-namco-2",
        "scale": {"z_target": 512, "z_dt": 512, "paper_tables": 512, "planted_feet": 512},
        # Two seeds of the z_target check: on its first the feet skated less without noise, the
        # opposite of the LSTM-512 sweep's one effect, and one seed has no spread to judge it by.
        "paper_size_checks": {"z_target": ["paper-s0", "none-s0", "paper-s1", "none-s1"],
                              "z_dt": ["paper-s0", "none-s0"],
                              # RTN against the method at the paper's size, beside paper@1024-s0..s1.
                              "paper_tables": ["paper-s0", "paper-s1", "rtn-s0", "rtn-s1"]},
        # Three seeds: on one, no noise skated less on the held-out content, the opposite of the
        # sweep's one effect beyond its spread, and only seeds can say whether that is noise.
        "heldout_checks": {"z_target": ["paper-s0", "none-s0", "paper-s1", "none-s1", "paper-s2", "none-s2"],
                           # Does the manifold help most on motion it has not seen?
                           "paper_tables": ["paper-s0", "paper-s1", "paper-s2", "rtn-s0", "rtn-s1", "rtn-s2"]},
        "jobs": 2,
        "parameters": {"manifold_checkpoint": "checkpoints/{dataset}/manifold.pt", "cache_dir": "{build}/cache",
                       "iterations": 2000, "batch_size": 128, "threads": 1, "evaluation_threads": 1, **_SWEEP_RECIPE,
                       "max_minutes": 0.0, "checkpoint_every": 25, "evaluate": True,
                       "robustness": True, "release_checkpoint": "", "n_examples": 0, "n_samples": 3, "seed": 0},
        "variants": {"z_target": None, "z_dt": None, "lstm_size": None, "paper_tables": None, "planted_feet": None},
    },
}


def get_sweep(sweep_name):
    """The variants of ``sweep_name``; a ``KeyError`` naming the known sweeps otherwise."""
    try:
        return SWEEPS[sweep_name]
    except KeyError:
        raise KeyError(f"unknown sweep {sweep_name!r}; known sweeps: {', '.join(sorted(SWEEPS))}") from None


def sweep_profile(profile):
    try:
        return SWEEP_PROFILES[profile]
    except KeyError:
        raise KeyError(f"unknown sweep profile {profile!r}; known: {', '.join(sorted(SWEEP_PROFILES))}") from None


def profile_variants(sweep_name, profile=None):
    """Every variant of a sweep under ``profile``: at the profile's scale for the sweep
    (:func:`at_scale`), followed by its paper-size checks (:func:`paper_size_check`). Without a
    profile, the sweep's variants as defined (at the paper's size)."""
    variants = list(get_sweep(sweep_name))
    if profile is None:
        return variants
    spec = sweep_profile(profile)
    scale = spec.get("scale", {}).get(sweep_name)
    by_name = {variant.name: variant for variant in variants}
    checks = [paper_size_check(by_name[name]) for name in spec.get("paper_size_checks", {}).get(sweep_name, [])]
    heldout = [heldout_check(by_name[name]) for name in spec.get("heldout_checks", {}).get(sweep_name, [])]
    return [at_scale(variant, scale) if scale else variant for variant in variants + heldout] + checks


def select_variants(sweep_name, names=None, profile=None):
    """The variants of a sweep named in ``names`` (in the sweep's order), or by default the
    profile's default list (all of :func:`profile_variants` for a profile listing None).
    Names are those under the profile: ``d=32`` at LSTM 512, ``paper@1024-s0`` for a check."""
    variants = profile_variants(sweep_name, profile)
    if not names and profile is not None:
        names = sweep_profile(profile)["variants"].get(sweep_name)
    if not names:
        return variants
    known = {variant.name for variant in variants}
    unknown = [name for name in names if name not in known]
    if unknown:
        raise ValueError(f"sweep {sweep_name} has no variant {', '.join(map(repr, unknown))}"
                         + (f" under profile {profile}" if profile else "") + f"; known: {', '.join(sorted(known))}")
    return [variant for variant in variants if variant.name in set(names)]


def profile_jobs(profile) -> int:
    """How many variants the sweep profile trains at once."""
    return int(sweep_profile(profile).get("jobs", 1))
