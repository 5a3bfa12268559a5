"""Two protocol folders' claims side by side, and whether each pair's 95% CIs overlap.

Usage: python experiments/compare_runs.py RUN_A RUN_B
Reads each folder's summary.json (written with its REPORT.md); prints a Markdown table of the claims
both hold whose values are "mean ± half-width", then how many pairs overlap.
"""

import pathlib
import re
import sys

from sfjax.storage import files, layout

INTERVAL = re.compile(r"^(-?[\d.]+) ± ([\d.]+)")


def intervals(folder: pathlib.Path) -> dict[str, tuple[float, float]]:
    out = {}
    for key, value in files.read_json(layout.Run(folder).summary).items():
        match = INTERVAL.match(value)
        if match:
            out[key] = (float(match[1]), float(match[2]))
    return out


def main(a: pathlib.Path, b: pathlib.Path) -> int:
    left, right = intervals(a), intervals(b)
    print(f"| claim | {a} | {b} | CIs overlap |\n| --- | --- | --- | --- |")
    overlaps = 0
    shared = [key for key in left if key in right]
    for key in shared:
        (m1, h1), (m2, h2) = left[key], right[key]
        overlap = abs(m1 - m2) <= h1 + h2
        overlaps += overlap
        print(f"| {key} | {m1:g} ± {h1:g} | {m2:g} ± {h2:g} | {'yes' if overlap else '**no**'} |")
    print(f"\n{overlaps} of {len(shared)} pairs overlap")
    return 0


if __name__ == "__main__":
    sys.exit(main(pathlib.Path(sys.argv[1]), pathlib.Path(sys.argv[2])))
