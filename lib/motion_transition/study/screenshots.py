"""Screenshots of the top-level reports, for a person to look at as a reader would.

    python -m motion_transition.study.screenshots [reports/bandai-namco-2 ...] [--out build/screenshots]
        [--width 1400] [--height 4000]

Each report (``*.html`` of each folder given, the index included) is opened in headless
Chromium (the Debian package ``chromium``) at the width a reader's browser has, and saved as a
PNG named after it under ``--out/<folder>/``. Prints one line per page; exits 1, naming what
is missing, when Chromium is not installed.
"""

from __future__ import annotations

import argparse
import shutil
import subprocess
import sys
from pathlib import Path

BROWSERS = ("chromium", "chromium-browser", "google-chrome")


def browser() -> str | None:
    """The headless-capable browser on this machine, or None."""
    return next((found for name in BROWSERS if (found := shutil.which(name))), None)


def screenshot(page: Path, out: Path, width: int, height: int, executable: str, timeout: float = 120.0) -> bool:
    """Render ``page`` into the PNG ``out``; True when the file was written."""
    out.parent.mkdir(parents=True, exist_ok=True)
    command = [executable, "--headless=new", "--no-sandbox", "--disable-gpu", "--hide-scrollbars",
               f"--window-size={width},{height}", f"--screenshot={out}", page.resolve().as_uri()]
    try:
        subprocess.run(command, capture_output=True, timeout=timeout, check=False)
    except subprocess.TimeoutExpired:
        return False
    return out.is_file() and out.stat().st_size > 0


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("folders", nargs="*", type=Path, default=[Path("reports/bandai-namco-2")])
    parser.add_argument("--out", type=Path, default=Path("build/screenshots"))
    parser.add_argument("--width", type=int, default=1400)
    parser.add_argument("--height", type=int, default=4000, help="pixels of each page captured, from its top")
    args = parser.parse_args(argv)
    executable = browser()
    if executable is None:
        print(f"no headless browser found ({', '.join(BROWSERS)}): install the Debian package chromium")
        return 1
    failed = 0
    for folder in args.folders:
        if not folder.is_dir():
            print(f"{folder}: not a folder of reports")
            failed += 1
            continue
        for page in sorted(folder.glob("*.html")):
            target = args.out / folder.name / f"{page.stem}.png"
            ok = screenshot(page, target, args.width, args.height, executable)
            failed += not ok
            print(f"{page} -> {target}" if ok else f"{page}: no screenshot written")
    return 1 if failed else 0


if __name__ == "__main__":
    sys.exit(main())
