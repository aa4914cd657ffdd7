"""The training command line, ``python -m motion_transition.train --config RUN.json``; under
``torchrun --nproc_per_node N`` the same command trains data-parallel on N ranks."""

from __future__ import annotations

import dataclasses
import json
import os
from pathlib import Path

import torch.distributed as dist

from motion_transition.training.config import TrainConfig, TrainingError
from motion_transition.training.trainer import train


def main(argv=None) -> int:
    """``python -m motion_transition.train --config RUN.json [--set key=value ...]``; under
    ``torchrun --nproc_per_node N`` the same command trains data-parallel on N ranks."""
    import argparse
    import sys

    parser = argparse.ArgumentParser(prog="python -m motion_transition.train", description=main.__doc__.split(";")[0])
    parser.add_argument("--config", type=Path, help="a JSON file of TrainConfig fields (a run's config.json will do)")
    parser.add_argument("--set", action="append", default=[], metavar="KEY=VALUE",
                        help="override one field; VALUE is JSON (a bare word is a string)")
    args = parser.parse_args(argv)
    fields = json.loads(args.config.read_text()) if args.config else {}
    for item in args.set:
        key, _, value = item.partition("=")
        try:
            fields[key] = json.loads(value)
        except json.JSONDecodeError:
            fields[key] = value
    known = {f.name for f in dataclasses.fields(TrainConfig)}
    unknown = sorted(set(fields) - known)
    if unknown:
        print(f"train: unknown TrainConfig fields: {', '.join(unknown)}", file=sys.stderr)
        return 2
    config = TrainConfig(**{k: tuple(v) if k == "betas" else v for k, v in fields.items()})
    try:
        outcome = train(config)
    except TrainingError as error:
        print(f"train: {error}", file=sys.stderr)
        return 1
    finally:
        if dist.is_available() and dist.is_initialized():
            dist.destroy_process_group()
    if int(os.environ.get("RANK", "0")) == 0:
        print(json.dumps(outcome))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
