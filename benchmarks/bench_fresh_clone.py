"""Time the README's first two commands on a fresh clone, and record what the README says of them.

    python benchmarks/bench_fresh_clone.py [--source .] [--json reports/fresh_clone.json] [--keep]

Clones ``--source`` (its committed HEAD, as CI does) into a temporary folder beside it, with
``../shared`` linked to the source's (where the tests expect it), then runs ``make study`` and ``make test`` there, one
after the other, timing each and reading pytest's count of passed, failed and skipped tests.
Prints the figures and writes them as JSON (the commit, the machine, its load average before
and after each command), which the README's set-up sentence is generated from. A command that
fails is recorded as failed with its last lines; the JSON says so and the script exits 1.
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import re
import shutil
import subprocess
import sys
import tempfile
import time
from pathlib import Path

REPO = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(REPO / "lib"))

from motion_transition.util import atomic  # noqa: E402
from motion_transition.util.hardware import cpu_name  # noqa: E402

COMMANDS = ("study", "test")


def pytest_counts(output: str) -> dict:
    """``{"passed": N, "failed": N, ...}`` from pytest's last summary line."""
    lines = [line for line in output.splitlines() if re.search(r"\d+ (passed|failed|error)", line)]
    if not lines:
        return {}
    return {word: int(count) for count, word in re.findall(r"(\d+) (passed|failed|skipped|errors?|xfailed|xpassed)",
                                                             lines[-1])}


def run(command: list[str], cwd: Path) -> dict:
    load_before = os.getloadavg()
    start = time.perf_counter()
    done = subprocess.run(command, cwd=cwd, capture_output=True, text=True)
    seconds = time.perf_counter() - start
    output = done.stdout + done.stderr
    return {"command": " ".join(command), "returncode": done.returncode, "seconds": round(seconds, 1),
            "loadavg_before": [round(x, 2) for x in load_before], "loadavg_after": [round(x, 2) for x in os.getloadavg()],
            "tail": output.splitlines()[-5:], "counts": pytest_counts(output)}


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--source", type=Path, default=REPO, help="the repository to clone (default: this one)")
    parser.add_argument("--json", type=Path, default=REPO / "reports" / "fresh_clone.json")
    parser.add_argument("--keep", action="store_true", help="keep the clone (its path is printed)")
    parser.add_argument("--note", default="", help="what else ran on the machine meanwhile, said in the JSON")
    args = parser.parse_args(argv)
    commit = subprocess.run(["git", "rev-parse", "--short", "HEAD"], cwd=args.source, capture_output=True,
                            text=True, check=True).stdout.strip()
    where = Path(tempfile.mkdtemp(prefix="fresh-clone-", dir=args.source.resolve().parent))
    clone = where / "repo"
    subprocess.run(["git", "clone", "--quiet", str(args.source.resolve()), str(clone)], check=True)
    shared = args.source.resolve().parent / "shared"
    if shared.is_dir():  # the data sets and documents the tests find at ../shared, as CI has them
        (where / "shared").symlink_to(shared, target_is_directory=True)
    results = {}
    for name in COMMANDS:
        results[name] = run(["make", name], clone)
        print(f"make {name}: {results[name]['seconds'] / 60:.1f} min, exit {results[name]['returncode']}"
              + (f", {results[name]['counts']}" if results[name]["counts"] else ""))
        if results[name]["returncode"] != 0:
            break
    record = {"commit": commit, "date": time.strftime("%Y-%m-%d"), "processor": cpu_name(),
              "cpu_count": os.cpu_count(), "platform": platform.platform(), "note": args.note, "commands": results,
              "ok": all(r["returncode"] == 0 for r in results.values()) and len(results) == len(COMMANDS)}
    atomic.write_text(args.json, json.dumps(record, indent=1) + "\n")
    print(f"-> {args.json}")
    if args.keep:
        print(f"the clone is kept at {clone}")
    else:
        shutil.rmtree(where, ignore_errors=True)
    return 0 if record["ok"] else 1


if __name__ == "__main__":
    sys.exit(main())
