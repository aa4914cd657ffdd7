"""The training command line, ``python -m motion_transition.train --config RUN.json``; under
``torchrun --nproc_per_node N`` the same command trains data-parallel on N ranks.

The fields are checked (:func:`motion_transition.training.config.config_from_fields`) before
any work: each mistake is one line on stderr naming where it was given, the field, the value
and what was expected, and the exit status is 2. Data that cannot be read is one line and
status 1.

Any folder or zip of BVH files of one skeleton trains with ``--set dataset=bvh --set
data_path=FOLDER_OR_ZIP`` and, where needed, ``--set skeleton_map=MAP.json`` and ``--set
bvh_split=RULE`` (:mod:`motion_transition.data.generic_bvh`)."""

from __future__ import annotations

import json
import os
import sys
from pathlib import Path

import torch.distributed as dist

from motion_transition.data.bvh import BVHError
from motion_transition.data.errors import DataError
from motion_transition.training.config import ConfigError, TrainingError, config_from_fields
from motion_transition.training.trainer import train


class UsageError(ValueError):
    """A command line that cannot be read (a missing or malformed --config, a bad --set)."""


def read_config_file(path: Path) -> dict:
    """The fields of a ``--config`` JSON file; a :class:`UsageError` naming the file otherwise."""
    try:
        text = path.read_text(encoding="utf-8")
    except FileNotFoundError:
        raise UsageError(f"--config {path}: no such file") from None
    except IsADirectoryError:
        raise UsageError(f"--config {path}: a folder, not a JSON file") from None
    except UnicodeDecodeError:
        raise UsageError(f"--config {path}: not UTF-8 text, so not a JSON file") from None
    except OSError as error:
        raise UsageError(f"--config {path}: cannot be read ({error.strerror})") from None
    try:
        fields = json.loads(text)
    except json.JSONDecodeError as error:
        raise UsageError(f"--config {path}: not valid JSON ({error.msg} at line {error.lineno}, "
                         f"column {error.colno})") from None
    if not isinstance(fields, dict):
        raise UsageError(f"--config {path}: expected a JSON object of TrainConfig fields, "
                         f"found a {type(fields).__name__}")
    return fields


def parse_setting(text: str) -> tuple[str, object]:
    """``--set KEY=VALUE`` to ``(key, value)``; VALUE is JSON when it parses, else a string."""
    key, sep, raw = text.partition("=")
    key = key.strip()
    if not sep or not key:
        raise UsageError(f"--set {text!r}: expected KEY=VALUE")
    try:
        return key, json.loads(raw)
    except json.JSONDecodeError:
        return key, raw


def command_line_fields(args) -> tuple[dict, dict]:
    """``(fields, origins)``: the TrainConfig fields of ``--config`` then ``--set`` (later ones
    win), and where each was given (the config file, or ``--set``), for the messages."""
    fields = read_config_file(args.config) if args.config else {}
    origins = dict.fromkeys(fields, str(args.config))
    for text in args.set:
        key, value = parse_setting(text)
        fields[key], origins[key] = value, "--set"
    return fields, origins


def _error(message: str) -> None:
    print(f"train: {message}", file=sys.stderr)


def build_parser():
    """The command-line interface."""
    import argparse

    parser = argparse.ArgumentParser(prog="python -m motion_transition.train", description=main.__doc__.split(";")[0],
                                     epilog="any BVH files of one skeleton: --set dataset=bvh --set data_path=FOLDER_OR_ZIP "
                                            "[--set skeleton_map=MAP.json] [--set bvh_split=every:10|regex:PATTERN|none]")
    parser.add_argument("--config", type=Path, help="a JSON file of TrainConfig fields (a run's config.json will do)")
    parser.add_argument("--set", action="append", default=[], metavar="KEY=VALUE",
                        help="override one field; VALUE is JSON (a bare word is a string)")
    return parser


def main(argv=None) -> int:
    """``python -m motion_transition.train --config RUN.json [--set key=value ...]``; under
    ``torchrun --nproc_per_node N`` the same command trains data-parallel on N ranks. Exits 0
    when trained, 1 when training stopped (:class:`TrainingError`), 2 on a bad command line."""
    args = build_parser().parse_args(argv)
    try:
        fields, origins = command_line_fields(args)
        config = config_from_fields(fields)
    except UsageError as error:
        _error(str(error))
        return 2
    except ConfigError as error:
        for problem in error.problems:
            origin = origins.get(problem.field.split(".")[0])   # None: a default the others contradict
            _error(f"{origin}: {problem.text}" if origin else problem.text)
        return 2
    try:
        outcome = train(config)
    except (TrainingError, DataError, BVHError) as error:
        _error(str(error))
        return 1
    finally:
        if dist.is_available() and dist.is_initialized():
            dist.destroy_process_group()
    if int(os.environ.get("RANK", "0")) == 0:
        print(json.dumps(outcome))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
