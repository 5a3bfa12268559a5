"""The numbers README and results/README.md state come from the committed run's files: the headline
table from summary.json, the claims table from REPORT.md (which tests/test_report.py recomputes)."""

import itertools
import pathlib
import re

from sfjax.storage import files

ROOT = pathlib.Path(__file__).parents[1]
CANONICAL = ROOT / "results" / "protocol-paper"
ROWS = {"skill library": "library_d32_{}", "goal transfer (GPI)": "goal_d32_{}", "speed transfer (GPI)": "speed_d32_{}",
        "speed reward-prediction NMSE, on-policy": "nmse_on-policy_speed_d32_{}"}


def table_after(text: str, header: str) -> list[list[str]]:
    """The cells of the Markdown table whose header row starts with ``header``."""
    rows = list(itertools.takewhile(lambda line: line.startswith("|"), text[text.index(header):].splitlines()))
    return [[cell.strip() for cell in row.strip("|").split("|")] for row in rows]


def test_readmes_headline_table_is_the_canonical_runs_summary():
    summary = files.read_json(CANONICAL / "summary.json")
    readme = (ROOT / "README.md").read_text()
    header, _, *cells = table_after(readme, "| phase | representation")
    agents = header[1:]
    assert [row[0] for row in cells] == list(ROWS)
    checked = 0
    for row in cells:
        for agent, cell in zip(agents, row[1:]):
            if cell:
                assert cell == summary[ROWS[row[0]].format(agent)], (row[0], agent)
                checked += 1
    assert checked == 18


def test_results_readmes_claims_table_is_the_canonical_report():
    report = (CANONICAL / "REPORT.md").read_text()
    table = (ROOT / "results" / "README.md").read_text()
    start = table.index("| claim | paper | measured")
    block = table[start:].split("\n\n")[0].strip()
    assert block in report
    assert len(re.findall(r"^\|", block, re.M)) == len(files.read_json(CANONICAL / "summary.json")) + 2


INTERVAL = re.compile(r"(-?\d[\d,]*(?:\.\d+)?) ± (\d+(?:\.\d+)?)")
COMPUTED = ["results/**/summary.json", "results/**/REPORT.md", "results/*/W_STUDY.md", "results/*/DYNAMICS.md",
            "results/*/FORCING.md", "results/*/SENSITIVITY.md"]  # what the committed code wrote (tests recompute each)


def test_every_interval_the_readmes_state_is_one_a_committed_table_computed():
    """Every "mean ± CI" of README.md and results/README.md is one that the code wrote into a
    committed table (or it, rounded to the digits the text gives): no number typed by hand."""
    computed = set()
    for pattern in COMPUTED:
        for path in ROOT.glob(pattern):
            computed |= {(float(m.replace(",", "")), float(h)) for m, h in INTERVAL.findall(path.read_text())}
    assert len(computed) > 300
    for doc in ("README.md", "results/README.md"):
        stated = INTERVAL.findall((ROOT / doc).read_text())
        for mean, half in stated:
            step = 0.5 * 10.0 ** -len(half.partition(".")[2]) + 1e-9  # rounded half up to the text's digits
            value = (float(mean.replace(",", "")), float(half))
            assert any(abs(m - value[0]) <= step and abs(h - value[1]) <= step for m, h in computed), f"{doc}: {mean} ± {half}"
