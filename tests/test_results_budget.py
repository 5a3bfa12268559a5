"""The committed results/ stays lean: a clone downloads what the tables and figures are computed
from, and a call to the GPU machine carries the whole tree beside the MuJoCo wheels."""

import pathlib
import subprocess

import pytest

ROOT = pathlib.Path(__file__).parents[1]
RESULTS_BUDGET = 38_500_000  # bytes of tracked files under results/ (36.8 MB today): the next study must fit
TREE_LIMIT = 40_000_000  # the whole tracked tree: 64 MiB a GPU call carries, less 11.5 MB of wheels, with room
LEFT_OUT = ("eval.csv", ".gif", "/tensorboard/", "/state/", "events.out.tfevents")  # .gitignore keeps them out


def tracked() -> list[str]:
    try:
        out = subprocess.run(["git", "ls-files", "-z"], cwd=ROOT, capture_output=True, text=True, check=True).stdout
    except (OSError, subprocess.CalledProcessError):
        pytest.skip("not a git checkout: no tracked files to measure")
    return [path for path in out.split("\0") if path and (ROOT / path).is_file()]


def test_results_and_the_whole_tree_stay_within_their_budgets():
    paths = tracked()
    size = lambda ps: sum((ROOT / p).stat().st_size for p in ps)
    results = [p for p in paths if p.startswith("results/")]
    assert size(results) <= RESULTS_BUDGET, f"results/ is {size(results) / 1e6:.1f} MB, over its budget"
    assert size(paths) < TREE_LIMIT, f"the tracked tree is {size(paths) / 1e6:.1f} MB"


def test_what_results_leaves_out_is_not_tracked():
    found = [p for p in tracked() if p.startswith("results/") and any(part in f"/{p}" for part in LEFT_OUT)]
    assert not found, found[:5]
    ignored = subprocess.run(["git", "check-ignore", "--no-index", "results/a/eval.csv", "results/a/state/x",
                              "results/a/tensorboard/x", "results/a/show.gif"], cwd=ROOT, capture_output=True, text=True)
    assert len(ignored.stdout.split()) == 4, ignored.stdout
