"""The README's Python examples, run as written."""

import pathlib
import re

import numpy as np
import pytest
from PIL import Image

README = pathlib.Path(__file__).parent.parent / "README.md"


def run_example(tag: str) -> dict:
    """The README's python block after ``<!-- api:TAG -->``, run; its namespace."""
    block = re.search(rf"<!-- api:{tag} -->\s*```python\n(.*?)```", README.read_text(), re.S).group(1)
    namespace = {}
    exec(compile(block, "README.md", "exec"), namespace)
    return namespace


@pytest.mark.slow
def test_readme_python_example_runs_as_written(tmp_path, monkeypatch, capsys):
    monkeypatch.chdir(tmp_path)
    namespace = run_example("example")
    returns = namespace["result"].returns()
    assert set(returns) == {"representation"} and returns["representation"].shape == (2,)  # baselines=False
    assert np.all(np.isfinite(returns["representation"]))
    assert "representation" in capsys.readouterr().out
    gif = Image.open(tmp_path / "runs" / "api" / "transfer.gif")
    assert gif.n_frames == 100
    assert (tmp_path / "runs" / "api" / "library-d32" / "library").is_dir()
    transfer = tmp_path / namespace["result"].path  # written as the command line writes a transfer's run folder
    assert transfer.parent == tmp_path / "runs" / "api" and transfer.name.startswith("transfer-custom-")
    assert (transfer / "params").is_dir() and (transfer / "metrics.json").is_file() and (transfer / "show.gif").is_file()


@pytest.mark.slow
def test_readme_sweep_example_runs_as_written(tmp_path, monkeypatch, capsys):
    monkeypatch.chdir(tmp_path)
    rows = run_example("sweep")["rows"]
    assert [(r["lambda_aux"], r["agent"]) for r in rows] == [(0.0, "representation"), (0.1, "representation")]
    assert all(len(r["library_per_seed"]) == 2 and np.isfinite(r["library_return"]) for r in rows)
    assert capsys.readouterr().out.count("representation") >= 2
    folder = tmp_path / "runs" / "api" / "sweep-lambda_aux"
    assert (folder / "sweep.csv").read_text().count("\n") == 3 and (folder / "sweep_lambda_aux.png").is_file()


def test_the_api_checks_as_the_command_line_does_before_anything_trains(tmp_path):
    """The API's arguments meet the command line's checks (one line, a ValueError), before a
    library loads or a program compiles; a library kept in memory cannot name a run folder."""
    import dataclasses

    from sfjax import api, tasks
    from sfjax.api import inputs
    from sfjax.envs import reacher
    from sfjax.storage import stored

    library = stored.Library({}, {}, 1, "library", tasks.named_family("library", reacher.ENV).tasks, env=reacher.ENV)
    with pytest.raises(inputs.UsageError, match="kept in memory has no run folder"):
        api.transfer(library, "goal", out=tmp_path)
    with pytest.raises(inputs.InputError, match="unknown task family 'reach'"):
        api.transfer(library, "reach", out=None)
    with pytest.raises(inputs.UsageError, match="--w-fit lstsq fits w' without it"):
        api.transfer(library, "goal", w_fit="lstsq", w_lr=1e-3, out=None)
    with pytest.raises(inputs.InputError, match="unknown agent walker"):
        api.train_library(["walker"], out=tmp_path)
    with pytest.raises(inputs.InputError, match="--set train: set it with the phase"):
        api.train_library(out=tmp_path, train="w")
    assert dataclasses.is_dataclass(library) and not any(tmp_path.iterdir())  # nothing claimed, nothing written


def test_the_api_is_pythonic_about_keywords_and_tasks(tmp_path):
    """A keyword that is neither an argument nor a Config field is a TypeError, as Python's own; a
    list of tasks, or one task, is a family; anything else is refused in one line."""
    from sfjax import api, tasks
    from sfjax.api import inputs
    from sfjax.envs import reacher

    with pytest.raises(TypeError, match="train_library\\(\\) got an unexpected keyword argument 'seed'"):
        api.train_library(["representation"], seed=3, out=tmp_path)
    goal, speed = tasks.goal_task(0.1, 0.05), tasks.speed_task(1.0, -1.0)
    listed = api.task_set([goal, speed], reacher.ENV)
    assert tasks.num_tasks(listed.tasks) == 2 and listed.name == f"custom-{tasks.digest(tasks.stack([goal, speed]))}"
    assert tasks.num_tasks(api.task_set(goal, reacher.ENV).tasks) == 1
    for bad in ([], [goal, "speed"], {"goal": [0.1, 0.05]}):
        with pytest.raises(inputs.InputError, match="tasks: a family's name"):
            api.task_set(bad, reacher.ENV)
    with pytest.raises(inputs.InputError, match="out of reach"):
        api.task_set([tasks.goal_task(0.5, 0.0)], reacher.ENV)
    assert not any(tmp_path.iterdir())


def test_a_run_that_would_learn_nothing_says_so(tmp_path, monkeypatch, capsys):
    """Steps at or below learning_starts leave every step to random acting: the library says so in
    one warning line before it trains, and says nothing of a run that learns."""
    from sfjax import api
    from sfjax.api import _library

    monkeypatch.setattr(_library, "run_library", lambda *a, **k: None)
    monkeypatch.setattr(_library, "load_library", lambda path, env: path)
    api.train_library(["representation"], seeds=1, steps=2_000, out=tmp_path, video=False)  # quick: learning at 2K
    err = capsys.readouterr().err
    assert "warning: 2000 steps are not above learning_starts (2000)" in err and len(err.strip().splitlines()) == 1
    api.train_library(["representation"], seeds=1, steps=4_000, out=tmp_path, video=False, force=True)
    assert "warning" not in capsys.readouterr().err


def test_the_newest_library_is_the_one_its_checkpoint_says_was_stored_last(tmp_path):
    """The default --library is the library stored last, by the commit time its orbax checkpoint
    records: a GIF drawn into the older run folder, or file times changed by a copy, do not count;
    an unfinished library is the default only where none is finished."""
    import json
    import os

    from sfjax import api

    (tmp_path / "library-d16").mkdir()  # unfinished, and the newest folder
    assert api.latest_library(tmp_path) == tmp_path / "library-d16"
    for d, committed, touched in ((8, 2_000, 3_000), (32, 3_000, 1_000)):
        library = tmp_path / f"library-d{d}" / "library"
        library.mkdir(parents=True)
        (library / "_CHECKPOINT_METADATA").write_text(json.dumps({"commit_timestamp_nsecs": committed}))
        os.utime(library, (touched, touched))  # file times that say otherwise
    (tmp_path / "library-d8" / "show-seed0.gif").write_bytes(b"GIF")  # the older run, looked at now
    assert api.latest_library(tmp_path) == tmp_path / "library-d32"


def test_the_papers_method_comes_first_in_every_default_listing():
    from sfjax import config

    names = ["no-aux fine-tuned", "from scratch", "attached", "reward", "representation fine-tuned", "representation"]
    assert sorted(names, key=config.paper_first) == ["representation", "reward", "attached", "representation fine-tuned",
                                                     "no-aux fine-tuned", "from scratch"]
