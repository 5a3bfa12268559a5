"""Figure 4 and the claims table of a protocol's folder, from the run folders its protocol.json records.

Usage: python experiments/report.py PROTOCOL_DIR
A thin wrapper of ``sfjax.phases.report`` (what ``python -m sfjax.run protocol`` writes as REPORT.md):
writes figure4_*.png and summary.json into PROTOCOL_DIR and prints the claims table as Markdown.
"""

import pathlib
import sys

from sfjax.phases import report

if __name__ == "__main__":
    root = pathlib.Path(sys.argv[1])
    print(report.claims_table(report.write_summary(root)))
