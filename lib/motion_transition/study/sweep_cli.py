"""The sweep command line, ``python -m motion_transition.sweeps``: train and render the chosen
variants of a sweep (:mod:`motion_transition.study.sweeps`), then print its table
(:mod:`motion_transition.study.sweep_results`)."""

from __future__ import annotations

import argparse
import json
import os
import sys
from pathlib import Path

from motion_transition.study import runner as study
from motion_transition.study.sweep_results import collect_sweep
from motion_transition.study.sweeps import (SWEEP_PROFILES, SWEEPS, base_parameters, failures, keep_manifolds,
                                            land_variants, profile_jobs, profile_variants, render_variant_pages,
                                            retire_variants, run_sweep, select_variants, sweep_dir)
from motion_transition.util import paths, repository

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
    add("--all", action="store_true", help="run every variant of the sweep (under the profile's scale and checks)")
    add("--jobs", type=int, default=None, help="variants trained at once (default: the profile's)")
    add("-p", "--parameter", action="append", default=[], metavar="KEY=VALUE",
        help="02_sampler parameter for every variant; VALUE is JSON if it parses (repeatable)")
    add("--reports-dir", default="reports")
    add("--build-dir", default=None, help=f"default: ${repository.BUILD_DIR_ENV} or build/")
    add("--force", action="store_true", help="rerun variants from scratch even when done")
    add("--list", action="store_true", help="only list the sweep's variants")
    add("--land-from", metavar="REPORTS_DIR", help="copy the --only variants, finished in another reports folder "
        "(a worktree's), into --reports-dir with their index rows, then stop")
    add("--retire", metavar="NAMES", help="comma-separated variants whose rendered reports a changed recipe "
        "superseded: delete them and their index rows (their run folders stay), then stop")
    add("--render-pages", action="store_true", help="write every finished variant's page again from its "
        "committed data folder (no run folder, no training), then stop")
    add("--score-by-content", action="store_true", help="score every finished variant (or the --only ones) "
        "whose summary has no figures by content group, again from its run folder's weights, into its data "
        "folder's by_content.json; then stop")
    add("--keep-manifolds", action="store_true", help="keep each finished manifold of the sweep's Table 1 rows "
        "(trained in --build-dir) in checkpoints/training/<dataset>/manifolds/<row>/, without its optimiser, so "
        "that the row's later seeds train on the same manifold on another machine; then stop")
    return parser


def main(argv=None):
    args = build_parser().parse_args(argv)
    try:
        paths.check_folder_options({"--build-dir": args.build_dir, "--reports-dir": args.reports_dir})
    except paths.PathProblem as err:
        print(f"sweeps: {err}", file=sys.stderr)
        return 2
    if args.build_dir is not None:
        os.environ[repository.BUILD_DIR_ENV] = str(Path(args.build_dir).resolve())
    if args.list:
        everything = profile_variants(args.sweep, args.profile)
        default = set(SWEEP_PROFILES[args.profile]["variants"].get(args.sweep) or [v.name for v in everything])
        for variant in everything:
            mark = "*" if variant.name in default else " "
            print(f"{mark} {variant.name:12s} {json.dumps(variant.parameters)}  {variant.description}")
        print(f"(* = run by default under --profile {args.profile})")
        return 0
    if args.land_from:
        dataset = args.dataset or SWEEP_PROFILES[args.profile]["dataset"]
        names = [n.strip() for n in (args.only or "").split(",") if n.strip()]
        if not names:
            print("sweeps: --land-from needs --only NAMES", file=sys.stderr)
            return 2
        try:
            for name in land_variants(args.sweep, names, dataset, args.land_from, args.reports_dir):
                print(f"landed {args.sweep}/{name}")
        except ValueError as err:
            print(f"sweeps: {err}", file=sys.stderr)
            return 2
        return 0
    if args.keep_manifolds:
        dataset = args.dataset or SWEEP_PROFILES[args.profile]["dataset"]
        outcome = keep_manifolds(args.sweep, dataset)
        for row, what in outcome.items():
            print(f"{args.sweep}/{row}: {what}")
        return 1 if any(what.startswith("not kept") for what in outcome.values()) else 0
    if args.render_pages:
        dataset = args.dataset or SWEEP_PROFILES[args.profile]["dataset"]
        pages = render_variant_pages(args.sweep, dataset, args.reports_dir)
        print(f"wrote {len(pages)} variant page(s) of {args.sweep} on {dataset}")
        return 0
    if args.score_by_content:
        from motion_transition.study.sweep_rescore import rescore_sweep

        dataset = args.dataset or SWEEP_PROFILES[args.profile]["dataset"]
        names = [n.strip() for n in (args.only or "").split(",") if n.strip()] or None
        outcome = rescore_sweep(args.sweep, dataset, args.reports_dir, names, data_path=args.data)
        scored = sum(v == "scored" for v in outcome.values())
        print(f"scored {scored} of {len(outcome)} variant(s) of {args.sweep} on {dataset} by content")
        return 0 if all(v in ("scored", "already scored") or "are gone" in v for v in outcome.values()) else 1
    if args.retire:
        dataset = args.dataset or SWEEP_PROFILES[args.profile]["dataset"]
        names = [n.strip() for n in args.retire.split(",") if n.strip()]
        retired = retire_variants(args.sweep, names, dataset, args.reports_dir)
        missing = [name for name in names if name not in retired]
        print(f"retired {len(retired)} report(s) of {args.sweep} on {dataset}: {', '.join(retired) or 'none'}"
              + (f"; no report of {', '.join(missing)}" if missing else ""))
        return 0
    try:
        overrides = dict(study.parse_override(text) for text in args.parameter)
        for key in ("dataset", "run_dir", "output_dir"):
            if key in overrides:
                raise ValueError(f"parameter {key!r} is set by the sweep; use --dataset for the data set")
        base = base_parameters(args.profile, args.dataset, args.data, overrides)
        names = [n.strip() for n in (args.only or "").split(",") if n.strip()]
        variants = (profile_variants(args.sweep, args.profile) if args.all
                    else select_variants(args.sweep, names, args.profile))
        jobs = args.jobs if args.jobs is not None else profile_jobs(args.profile)
        records = run_sweep(args.sweep, variants, base, base["dataset"], args.reports_dir, args.build_dir,
                            force=args.force, jobs=jobs)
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
