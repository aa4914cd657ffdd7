"""Everything written from the committed reports, in one command, after a render or a landed
run: ``python -m motion_transition.study.refresh``. It writes the README's headline and the results
document's generated blocks (:mod:`~motion_transition.study.front_door`), each data set's report
index (its headline follows the reports), and ``docs/provenance.md``
(:mod:`~motion_transition.study.provenance`). Nothing is trained, rendered or timed.
"""

from __future__ import annotations

import sys
from pathlib import Path

from motion_transition.study import front_door, provenance
from motion_transition.study.reports import add_to_index
from motion_transition.study.sweep_claims import readme_claims


def rewrite_indexes(reports_dir="reports") -> list[Path]:
    """Write each data set's report index again (``reports/<dataset>/index.html``)."""
    written = []
    for index in sorted(Path(reports_dir).glob("*/index.json")):
        add_to_index(index.parent, {})
        written.append(index.with_suffix(".html"))
    return written


def main() -> int:
    print(f"rewrote {front_door.rewrite_readme()}")
    results = front_door.rewrite_results()
    front_door.rewrite_blocks(results, {"claims": "\n" + readme_claims("bandai-namco-2")})
    print(f"rewrote {results}")
    for page in rewrite_indexes():
        print(f"rewrote {page}")
    return provenance.main([])


if __name__ == "__main__":
    sys.exit(main())
