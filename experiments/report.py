"""Figure 4 and the claims table of a folder of run folders (say results/), from their metrics.

Usage: python experiments/report.py RESULTS_DIR
A thin wrapper of ``sfjax.views.report`` (what ``python -m sfjax.run protocol`` writes as REPORT.md):
writes figure4_*.png and summary.json into RESULTS_DIR and prints the claims table as Markdown.
"""

import pathlib
import sys

from sfjax.views import report

if __name__ == "__main__":
    root = pathlib.Path(sys.argv[1])
    print(report.claims_table(report.write_summary(root)))
