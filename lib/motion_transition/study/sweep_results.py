"""What a finished sweep says: its variants' summaries gathered into one long table, the noise
and time-embedding curves each variant's config implies, the figures of notebooks 04, 05 and 07,
and the set-up they share (:func:`sweep_notebook`). The effects against the paper's setting
with their seed spread: :mod:`motion_transition.study.sweep_effects`."""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import numpy as np
import pandas as pd

from motion_transition.evaluation.experiments import realtime_frame_latency, realtime_generator
from motion_transition.evaluation.latency import measure_read_rate, pool_records, read_latency
from motion_transition.models.model import SamplerConfig, target_noise_scale, time_to_arrival_embedding
from motion_transition.training.config import PAPER_SAMPLER_ITERATIONS
from motion_transition.study.sweeps import (BY_CONTENT_FILE, DONE_MARKER, SWEEP_PROFILES, SWEEPS, Variant, base_parameters, failures, group_of,
                                            profile_jobs, read_json, run_sweep, sampler_defaults, select_variants,
                                            sweep_dir, under_root)

# --------------------------------------------------------------------------- collecting

TABLE_COLUMNS = ["variant", "group", "seed", "section", "method", "metric", "length", "condition", "value"]


def _summaries(sweep_name, dataset, reports_dir, variants):
    directory = sweep_dir(sweep_name, dataset, reports_dir)
    names = None if variants is None else [v.name if isinstance(v, Variant) else v for v in variants]
    order = {name: i for i, name in enumerate(names or [variant.name for variant in SWEEPS.get(sweep_name, ())])}
    found = sorted(directory.glob("*_data/summary.json"),
                   key=lambda p: (order.get(p.parent.name[: -len("_data")], len(order)), p.parent.name))
    for path in found:
        name = path.parent.name[: -len("_data")]
        if names is not None and name not in names:
            continue
        summary = read_json(path)
        if summary is not None:
            if "benchmark_by_content" not in summary:
                # A variant trained before 02 scored by content, scored again from its weights
                # (study.sweep_rescore): kept beside its summary, which stays as 02 wrote it.
                scored = read_json(path.parent / BY_CONTENT_FILE)
                if scored is not None:
                    summary = {**summary, "benchmark_by_content": scored["benchmark_by_content"]}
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
    for group, part in summary.get("benchmark_by_content", {}).items():
        # the benchmark on one content group's windows: the group is the row's condition
        for method, per_metric in part.items():
            if isinstance(per_metric, dict):
                for metric, values in per_metric.items():
                    for n, value in values.items():
                        add("by_content", method, metric, value, length=int(n), condition=group)
    for record in summary.get("far_targets", []):
        for metric, value in record.items():
            if metric not in ("method", "target"):
                add("far_targets", record.get("method"), metric, value, condition=record.get("target"))
    for record in summary.get("changed_duration", []):
        for metric, value in record.items():
            if metric not in ("method", "frames", "speed", "n_windows"):
                add("changed_duration", record.get("method"), metric, value, length=int(record["frames"]),
                    condition=record.get("speed"))
    for record in summary.get("noise_loudness", []):
        for metric in ("noise_to_target", "noise_to_offset"):
            add("noise", "model", metric, record.get(metric), length=int(record["dt"]))
    if summary.get("realtime"):
        # the real-time latency, of whichever form the report holds, with the CPU that timed it
        # as its condition: figures of two processors are not one measurement
        latency = read_latency(summary["realtime"])
        for metric, value in latency.as_dict().items():
            add("realtime", "model", metric, value, condition=latency.cpu_model)
    config = summary.get("config", {})
    for metric in ("lstm_size", "encoder_hidden", "encoding_size"):
        add("size", "model", metric, config.get(metric))
    schedule = summary.get("schedule", {})
    for metric in ("iterations_done", "training_seconds", "epochs"):
        add("training", "model", metric, schedule.get(metric))
    if losses is not None and len(losses) and "loss" in losses:
        add("training", "model", "final_loss", float(losses["loss"].iloc[-1]))
    return rows


def collect_sweep(sweep_name, dataset, reports_dir="reports", variants=None):
    """Every variant's ``summary.json`` of a sweep in one long table.

    Columns: ``variant``, ``group`` (the name without its seed suffix), ``seed``, ``section``
    ("benchmark", "far_targets", "changed_duration", "realtime", "training"), ``method``
    ("model", "interp", "ground_truth"), ``metric``, ``length`` (transition frames: the
    benchmark length, or the requested duration), ``condition`` (the far target's factor, "2x",
    the duration's speed, or the CPU that timed a real-time latency), ``value``. ``variants``:
    names (or :class:`Variant`) to keep; None keeps all found.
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


def robustness_wide(table, groups, metrics=("foot_skate", "last_frame_to_target_cm")):
    """The model's far-target and changed-duration figures, one row per group of ``groups`` (in
    that order; means over seeds), one column per section, metric and setting."""
    robust = table[table["section"].isin(["far_targets", "changed_duration"]) & (table["method"] == "model")
                   & table["metric"].isin(metrics) & table["group"].isin(groups)]
    robust = robust.sort_values(["section", "metric", "length", "condition"]).assign(setting=lambda t: setting_label(t))
    return robust.pivot_table(index="group", columns=["section", "metric", "setting"], values="value",
                              aggfunc="mean", sort=False).reindex(groups)


def config_per_group(configs: dict) -> dict:
    """``{group: config}`` from ``{variant: config}``: the first run of each group, whose seeds
    share its configuration; the checks (``<group>@<tag>``) are left out."""
    chosen = {}
    for name, config in configs.items():
        if "@" not in name:
            chosen.setdefault(group_of(name), config)
    return chosen


def noise_decay_curve(config, dts):
    """``λ(dt)`` of a sampler configuration (a dict with the z_target knobs, as in
    ``summary.json``'s ``config`` or a variant's parameters): 0 without target noise, 1 at every
    dt for constant noise, else :func:`motion_transition.models.model.target_noise_scale`."""
    dts = np.asarray(dts, dtype=float)
    if not config.get("target_noise", SamplerConfig.target_noise):
        return np.zeros(len(dts))
    if not config.get("noise_decay", SamplerConfig.noise_decay):
        return np.ones(len(dts))
    return target_noise_scale(dts, config.get("t_zero", SamplerConfig.t_zero),
                              config.get("t_period", SamplerConfig.t_period)).numpy().astype(float)


def variant_noise_std(config: dict) -> float:
    """The standard deviation of the noise a recorded config adds (0 when its noise is off)."""
    if not config.get("target_noise", SamplerConfig.target_noise):
        return 0.0
    return float(config.get("target_noise_std", SamplerConfig.target_noise_std))


def time_embedding_map(config, dts, total_size=None):
    """``z_dt`` (len(dts), encoding size) of a configuration; zeros without the embedding."""
    total = total_size or config.get("encoding_size", SamplerConfig.encoding_size)
    if not config.get("time_embedding", SamplerConfig.time_embedding):
        return np.zeros((len(dts), total))
    size = int(config.get("time_embedding_size", SamplerConfig.time_embedding_size))
    return time_to_arrival_embedding(np.asarray(dts, dtype=float), size, total,
                                     float(config.get("time_embedding_clamp", SamplerConfig.time_embedding_clamp))).numpy()


def variant_config(variant, defaults=None):
    """A variant's sampler knobs merged over 02_sampler's defaults (for plots before a run)."""
    defaults = sampler_defaults() if defaults is None else defaults
    return {**defaults, **variant.parameters}


# --------------------------------------------------------------------------- figures


# Transition lengths of the sampler's training (5-30 frames) in three bins: a batch's random length
# moves its loss by more than training does over hundreds of steps, so curves are compared per bin.
LENGTH_BINS = ((5, 12), (13, 21), (22, 30))


def loss_curves(losses: pd.DataFrame, column: str = "loss", x: str = "step", window: int = 9) -> pd.DataFrame:
    """Each variant's ``column`` smoothed by a centred rolling median of ``window`` logged points,
    within each transition-length bin of :data:`LENGTH_BINS` when the log has the
    ``transition`` column (older logs: one bin, "all"). Columns: variant, group, seed, bin,
    ``x`` ("step" or "seconds"), value."""
    out = []
    for variant, log in losses.groupby("variant", sort=False):
        log = log.sort_values(x)
        has_length = "transition" in log and log["transition"].notna().any()
        bins = [(f"{lo}-{hi} frames", log[(log["transition"] >= lo) & (log["transition"] <= hi)]) for lo, hi in LENGTH_BINS] \
            if has_length else [("all", log)]
        for label, part in bins:
            if part.empty:
                continue
            smooth = part[column].rolling(window, center=True, min_periods=1).median()
            out.append(pd.DataFrame({"variant": variant, "group": part["group"].iloc[0] if "group" in part else variant,
                                     "seed": part["seed"].iloc[0] if "seed" in part else None, "bin": label,
                                     x: part[x].to_numpy(), "value": smooth.to_numpy()}))
    return pd.concat(out, ignore_index=True) if out else pd.DataFrame(columns=["variant", "group", "seed", "bin", x, "value"])


def loss_flattening(losses: pd.DataFrame, column: str = "loss", last: float = 0.25, window: int = 9) -> pd.DataFrame:
    """How much each variant's loss still fell in the last ``last`` fraction of its training
    wall clock, per transition-length bin (curves of :func:`loss_curves` against seconds):
    the smoothed loss where that stretch starts and at the end, the relative drop over it and
    that drop per 10 minutes. A plateau is a drop per 10 minutes near zero. Columns: variant,
    group, bin, minutes, loss_before, loss_end, relative_drop, drop_per_10_min."""
    curves = loss_curves(losses, column, "seconds", window)
    rows = []
    for (variant, label), curve in curves.groupby(["variant", "bin"], sort=False):
        curve = curve.sort_values("seconds")
        end = float(curve["seconds"].iloc[-1])
        start = end * (1.0 - last)
        before = curve[curve["seconds"] <= start]
        if before.empty or end <= 0:
            continue
        loss_before, loss_end = float(before["value"].iloc[-1]), float(curve["value"].iloc[-1])
        drop = (loss_before - loss_end) / loss_before if loss_before else np.nan
        stretch_minutes = (end - float(before["seconds"].iloc[-1])) / 60.0
        rows.append({"variant": variant, "group": curve["group"].iloc[0], "bin": label, "minutes": end / 60.0,
                     "loss_before": loss_before, "loss_end": loss_end, "relative_drop": drop,
                     "drop_per_10_min": drop * 10.0 / stretch_minutes if stretch_minutes > 0 else np.nan})
    return pd.DataFrame(rows, columns=["variant", "group", "bin", "minutes", "loss_before", "loss_end",
                                       "relative_drop", "drop_per_10_min"])


# --------------------------------------------------------------------------- the size sweep

FRONTIER_METRICS = (("L2P", 30), ("foot_skate", 30), ("arrival_cm", 30), ("L2P", 5), ("L2P", 45))


# The fastest and slowest round's median of a retimed variant: how much a shared host moved it.
ROUND_LATENCIES = ("ms_per_frame_best_round", "ms_per_frame_worst_round")


def timing_cpu(table: pd.DataFrame, latency: str = "ms_per_frame_median") -> str:
    """The CPU that timed the most of ``table``'s real-time ``latency`` rows (their ``condition``;
    "" for rows that do not name one), the first by name among equals; "" when there are none."""
    rows = table[(table["section"] == "realtime") & (table["metric"] == latency)]
    if rows.empty:
        return ""
    counts = rows["condition"].where(rows["condition"].notna(), "").astype(str).value_counts()
    return min(counts.index, key=lambda cpu: (-counts[cpu], cpu))


def size_frontier(table: pd.DataFrame, latency: str = "ms_per_frame_median", cpu: str | None = None) -> pd.DataFrame:
    """One row per group of the size sweep, means over its seeds: the sampler's widths, the
    real-time latency (ms per frame) and the benchmark scores of :data:`FRONTIER_METRICS`
    (columns "L2P@30" and so on), smallest LSTM first; ``n_seeds`` counts the seeds. The
    latencies are means over the seeds timed on one CPU only, ``cpu`` or by default
    :func:`timing_cpu` (column ``latency_cpu``; ``latency_seeds`` counts those seeds): another
    processor prices the sizes differently, so a seed timed elsewhere is left out, never
    averaged in. The latencies of :data:`ROUND_LATENCIES` are NaN for a group no round of
    :meth:`SweepNotebook.retime` timed."""
    model = table[table["method"] == "model"]
    cpu = timing_cpu(model, latency) if cpu is None else cpu
    host = model["condition"].where(model["condition"].notna(), "").astype(str)
    timed_here = model[(model["section"] == "realtime") & (host == cpu)]
    rows = {}
    for group, part in model.groupby("group", sort=False):
        row = {"n_seeds": int(part["seed"].nunique())}
        for metric in ("lstm_size", "encoder_hidden", "encoding_size"):
            values = part[(part["section"] == "size") & (part["metric"] == metric)]["value"]
            row[metric] = int(values.iloc[0]) if len(values) else np.nan
        timings = timed_here[timed_here["group"] == group]
        row["latency_cpu"] = cpu
        row["latency_seeds"] = int(timings[timings["metric"] == latency]["seed"].nunique())
        for metric in (latency, "ms_per_frame_p90", *ROUND_LATENCIES):
            values = timings[timings["metric"] == metric]["value"]
            row[metric] = float(values.mean()) if len(values) else np.nan
        for metric, length in FRONTIER_METRICS:
            values = part[(part["section"] == "benchmark") & (part["metric"] == metric) & (part["length"] == length)]["value"]
            row[f"{metric}@{length}"] = float(values.mean()) if len(values) else np.nan
        rows[group] = row
    frontier = pd.DataFrame.from_dict(rows, orient="index")
    frontier.index.name = "group"
    return frontier.sort_values("lstm_size") if len(frontier) else frontier


def frontier_seeds(table: pd.DataFrame) -> pd.DataFrame:
    """Each seed's benchmark scores of :data:`FRONTIER_METRICS`, one row per run indexed by its
    group (columns as :func:`size_frontier` names them): the spread a frontier's points are
    drawn with."""
    bench = table[(table["method"] == "model") & (table["section"] == "benchmark")]
    rows = []
    for (group, variant), part in bench.groupby(["group", "variant"], sort=False):
        row = {"group": group}
        for metric, length in FRONTIER_METRICS:
            values = part[(part["metric"] == metric) & (part["length"] == length)]["value"]
            row[f"{metric}@{length}"] = float(values.iloc[0]) if len(values) else np.nan
        rows.append(row)
    return pd.DataFrame(rows).set_index("group") if rows else pd.DataFrame()


def budget_text(frontier: pd.DataFrame, budget_ms: float = 1.0, latency: str = "ms_per_frame_median") -> str:
    """The sentence naming the sizes of a :func:`size_frontier` whose ``latency`` is within
    ``budget_ms`` per frame, each with its latency and, where it was retimed in rounds, the
    range of its rounds' medians; the CPU that timed them, where the frontier names one."""
    def one(row):
        rounds = (f"; its rounds {row[ROUND_LATENCIES[0]]:.3f}-{row[ROUND_LATENCIES[1]]:.3f}"
                  if np.isfinite(row.get(ROUND_LATENCIES[0], np.nan)) else "")
        return f"LSTM {int(row['lstm_size'])} ({row[latency]:.3f} ms{rounds})"

    fast_enough = frontier[frontier[latency] <= budget_ms]
    named = ", ".join(one(row) for _, row in fast_enough.iterrows()) or "none of the sizes"
    cpus = set(frontier["latency_cpu"].dropna()) - {""} if "latency_cpu" in frontier else set()
    host = f", on {cpus.pop()}" if len(cpus) == 1 else ""
    return f"Within {budget_ms:g} ms per frame here (the median over all rounds{host}): {named}."


# --------------------------------------------------------------------------- notebooks 04 and 05


# The SamplerConfig fields that set the real-time step's shapes.
SIZE_FIELDS = ("lstm_size", "encoder_hidden", "encoding_size", "time_embedding_size")


def _sampler_sizes(parameters: dict) -> dict:
    """The sampler sizes a variant's parameters give (the paper's where they set none)."""
    return {field: int(parameters.get(field, getattr(SamplerConfig, field))) for field in SIZE_FIELDS}


def _changed_settings(variant: Variant) -> str:
    """The settings ``variant`` gives other values than the sampler's and the trainer's defaults
    (the paper's), sizes and seed aside (shown apart): ``"name = value"``, joined; its own
    manifold's settings and another split said in words; ``"—"`` for none."""
    from motion_transition.training.config import TrainConfig

    said = []
    for name, value in variant.parameters.items():
        if name in SIZE_FIELDS or name in ("seed", "manifold_checkpoint"):
            continue
        if name == "split":
            said.append(f"trained on the {value} split")
            continue
        default = getattr(SamplerConfig, name, getattr(TrainConfig, name, None))
        if value != default:
            said.append(f"{name} = {value:g}" if isinstance(value, float) else f"{name} = {value}")
    said += [f"its own manifold, {name} = {value}" for name, value in variant.manifold.items()]
    return "; ".join(said) or "—"


def _weights_of(marker) -> Path | None:
    """``inference.pt`` of the run folder a done-marker says trained the variant, or None."""
    if not marker or not marker.get("trained_in"):
        return None
    path = under_root(marker["trained_in"]) / "inference.pt"
    return path if path.is_file() else None


@dataclass
class SweepNotebook:
    """What notebooks 04 and 05 share: the chosen variants, their base parameters, the
    notebook's data folder and the reports folder the sweep's variants publish in."""

    sweep: str
    dataset: str
    profile_budget: str
    chosen: list
    base: dict
    out: Path
    reports_dir: Path

    @property
    def names(self) -> list[str]:
        return [v.name for v in self.chosen]

    def variants_table(self) -> pd.DataFrame:
        """One row per chosen variant: what it tests, its parameters, the sampler sizes it trains
        at (the paper's where it sets none, as a paper-size check does), its seed and whether it
        has finished (its report's done-marker exists; a sweep is completed over several sittings,
        and the results below gather only the finished ones)."""
        return pd.DataFrame([{"variant": v.name, "group": v.group, "what it tests": v.description, **v.parameters,
                              **_sampler_sizes(v.parameters), "seed": v.parameters.get("seed", self.base["seed"]),
                              "finished": self._done_marker(v.name) is not None}
                             for v in self.chosen])

    def variants_overview(self) -> pd.DataFrame:
        """:meth:`variants_table` as a reader takes it in: one row per group, what it changes
        from the method's settings (in the settings' own names), the sampler's sizes, its seeds
        and how many have finished. The per-variant table is written to ``variants.csv``."""
        table = self.variants_table()
        table.drop(columns=["what it tests"]).to_csv(self.out / "variants.csv", index=False)
        rows = []
        for group, members in table.groupby("group", sort=False):
            first = next(v for v in self.chosen if v.name == members["variant"].iloc[0])
            sizes = " / ".join(str(int(members[f].iloc[0])) for f in SIZE_FIELDS)
            rows.append({"group": group, "changes from the method": _changed_settings(first),
                         "LSTM / encoder / encoding / z_dt sizes": sizes,
                         "seeds": ", ".join(str(int(s)) for s in members["seed"]),
                         "finished": f"{int(members['finished'].sum())} of {len(members)}"})
        return pd.DataFrame(rows).set_index("group")

    def run(self, run_sweeps: bool = True):
        """Run (or resume, or reuse) the variants when ``run_sweeps``, then gather them:
        (records or None, the long table, each variant's recorded config). The table is
        written to ``<out>/<sweep>_table.csv``."""
        records = None
        if run_sweeps:
            records = run_sweep(self.sweep, self.chosen, self.base, self.dataset, reports_dir=self.reports_dir,
                                jobs=profile_jobs(self.profile_budget))
            failed = failures(records)
            if failed:
                raise RuntimeError("variants failed:\n" + "\n".join(failed))
            records = pd.DataFrame(records)[["variant", "status", "wall_s", "html"]]
        table = collect_sweep(self.sweep, self.dataset, self.reports_dir, variants=self.names)
        if table.empty:
            raise RuntimeError(f"no results of sweep {self.sweep} for {self.dataset} yet: run with run_sweeps=True")
        table.to_csv(self.out / f"{self.sweep}_table.csv", index=False)
        return records, table, collect_configs(self.sweep, self.dataset, self.reports_dir, self.names)

    def describe(self, table: pd.DataFrame) -> str:
        groups = ", ".join(dict.fromkeys(table["group"]))
        return f"{table['variant'].nunique()} variants, {len(table)} rows; groups: {groups}"

    def losses(self) -> pd.DataFrame:
        return collect_losses(self.sweep, self.dataset, self.reports_dir, self.names)

    def checkpoint_of(self, name: str) -> Path | None:
        """The inference weights a finished variant was evaluated with (``inference.pt`` of the
        run folder that trained it, its marker's ``trained_in``), or None when that is gone."""
        return _weights_of(self._done_marker(name))

    def _done_marker(self, name: str) -> dict | None:
        """The done-marker a finished variant of this sweep left in its report's data folder."""
        return read_json(sweep_dir(self.sweep, self.dataset, self.reports_dir) / f"{name}_data" / DONE_MARKER)

    def stand_in_of(self, name: str) -> tuple[str, Path] | None:
        """``(sweep/variant, inference.pt)`` of another finished variant of this data set, in any
        sweep, whose sampler has the sizes of ``name``'s, for timing ``name`` when its own run
        folder is gone: the real-time step's cost depends on its shapes, not on its weights (the
        target noise and the clamp do not enter the step's graph). None when no such run folder
        is left."""
        own = self._done_marker(name)
        if not own:
            return None
        sizes = _sampler_sizes(own.get("parameters", {}))
        for sweep_name in SWEEPS:
            for marker_path in sorted(sweep_dir(sweep_name, self.dataset, self.reports_dir).glob(f"*_data/{DONE_MARKER}")):
                marker = read_json(marker_path)
                weights = _weights_of(marker)
                if weights is not None and _sampler_sizes(marker.get("parameters", {})) == sizes:
                    return f"{sweep_name}/{marker['variant']}", weights
        return None

    def retime(self, table: pd.DataFrame, bench, rounds: int = 10, repeats: int = 20, previous=None) -> pd.DataFrame:
        """``table`` with each variant's real-time latency measured again here, on one thread
        (meant for a quiet machine): the variants train two at a time, so the figure a report
        measured may have shared the cores with another run. The variants are timed in turn,
        ``rounds`` times (each turn ``repeats`` transitions of 30 frames, the order rotated every
        round), and each figure is over all its frames: a slow spell of the host falls on every
        variant alike instead of on whichever ran then; rows :data:`ROUND_LATENCIES` give the
        fastest and slowest round's median. A variant whose run folder is gone is timed on the
        weights of a stand-in of the same sizes (:meth:`stand_in_of`), and keeps its report's
        figure only when there is none; column ``timed`` says which is which, and ``condition``
        names the CPU each figure was timed on.

        ``rounds`` 0 times nothing (the host is busy): each variant keeps the latencies an
        earlier run of this notebook timed here, read from ``previous`` (the table it wrote), and
        its report's figure where there are none."""
        table = table.copy()
        table["condition"] = table["condition"].astype(object)     # it takes the CPU's name
        table["timed"] = np.where(table["section"] == "realtime", "in its report", "")
        if rounds == 0:
            return self._kept_timing(table, previous)
        timed = {}
        for name in self.names:
            if not (table["variant"] == name).any():
                continue
            checkpoint, how = self.checkpoint_of(name), "here, alone"
            if checkpoint is None:
                stand_in = self.stand_in_of(name)
                if stand_in is None:
                    continue
                how = f"here, alone, on the weights of {stand_in[0]} (the same sizes; its own are gone)"
                checkpoint = stand_in[1]
            timed[name] = (realtime_generator(checkpoint), f"{how}, {rounds} interleaved rounds")
        rounds_of = {name: [] for name in timed}
        names = list(timed)
        read_rate = measure_read_rate() if names else None    # once, for every timing
        for round_index in range(rounds if names else 0):
            shift = round_index % len(names)
            for name in names[shift:] + names[:shift]:
                rounds_of[name].append(realtime_frame_latency(timed[name][0], bench, repeats=repeats,
                                                              read_rate_gbs=read_rate))
        added = []
        for name, (_, how) in timed.items():
            pooled = pool_records(rounds_of[name])     # every frame of its rounds, on this one host
            if pooled.quiet is False:
                how += (f" (load average {max(pooled.load_average_before, pooled.load_average_after):.1f}: "
                        f"not a quiet host)")
            for metric in ("ms_per_frame_median", "ms_per_frame_p90"):
                rows = (table["variant"] == name) & (table["section"] == "realtime") & (table["metric"] == metric)
                table.loc[rows, ["value", "timed", "condition"]] = [getattr(pooled, metric), how, pooled.cpu_model]
            round_medians = [record.ms_per_frame_median for record in rounds_of[name]]
            row = table[(table["variant"] == name)].iloc[0]
            for metric, value in zip(ROUND_LATENCIES, (min(round_medians), max(round_medians))):
                added.append({**{column: row[column] for column in ("variant", "group", "seed")}, "section": "realtime",
                              "method": "model", "metric": metric, "length": np.nan, "condition": pooled.cpu_model,
                              "value": value, "timed": how})
        return pd.concat([table, pd.DataFrame(added, columns=table.columns)], ignore_index=True) if added else table

    def _kept_timing(self, table: pd.DataFrame, previous) -> pd.DataFrame:
        if previous is None or not Path(previous).is_file():
            return table
        earlier = pd.read_csv(previous, keep_default_na=False, na_values=[""])
        if "timed" not in earlier.columns:
            return table
        earlier = earlier[(earlier["section"] == "realtime") & earlier["timed"].astype(str).str.startswith("here")]
        earlier = earlier[earlier["variant"].isin(set(table["variant"]))]
        if earlier.empty:
            return table
        note = " (kept from an earlier quiet run of this notebook)"
        for _, row in earlier.iterrows():
            rows = (table["variant"] == row["variant"]) & (table["section"] == "realtime") & \
                   (table["metric"] == row["metric"])
            if rows.any():
                table.loc[rows, ["value", "timed", "condition"]] = [row["value"], str(row["timed"]) + note,
                                                                     row["condition"]]
        added = earlier[earlier["metric"].isin(ROUND_LATENCIES)].assign(timed=lambda f: f["timed"].astype(str) + note)
        return pd.concat([table, added[table.columns]], ignore_index=True) if len(added) else table

    def budget_line(self) -> str:
        iterations, batch = int(self.base["iterations"]), int(self.base["batch_size"])
        spec = SWEEP_PROFILES[self.profile_budget]
        scale = spec.get("scale", {}).get(self.sweep)
        checks = spec.get("paper_size_checks", {}).get(self.sweep)
        size = f"at LSTM {scale}" if scale else "at the paper's size"
        if scale and checks:
            size += f" (paper-size checks at {SamplerConfig.lstm_size})"
        fraction = iterations / PAPER_SAMPLER_ITERATIONS
        samples = iterations * batch / (PAPER_SAMPLER_ITERATIONS * 32)
        return (f"Trained with `{self.profile_budget}` budgets: {iterations:,} iterations of batch {batch} per variant "
                f"on `{self.dataset}`, {size}: {100 * fraction:.2g} % of the paper's {PAPER_SAMPLER_ITERATIONS:,} "
                f"iterations ({100 * samples:.2g} % of its samples at batch 32).")


def sweep_notebook(sweep: str, variants, profile_budget: str, dataset: str, data_path: str, output_dir: str,
                   seed: int = 0, iterations=None, batch_size=None, manifold_checkpoint=None,
                   reports_dir="reports") -> SweepNotebook:
    """The set-up of notebooks 04, 05 and 07 from their parameters (``None``: the budget's value).
    ``reports_dir``: the reports folder the variants publish in (``<reports_dir>/<dataset>/ablations/``),
    which the study runner gives the notebook; ``output_dir`` is only the notebook's own data
    folder, staged elsewhere while the notebook runs."""
    out = Path(output_dir)
    out.mkdir(parents=True, exist_ok=True)
    chosen = select_variants(sweep, variants, profile_budget)
    base = base_parameters(profile_budget, dataset, data_path,
                           {"seed": seed, "iterations": iterations, "batch_size": batch_size,
                            "manifold_checkpoint": manifold_checkpoint})
    return SweepNotebook(sweep, dataset, profile_budget, chosen, base, out, Path(reports_dir))
