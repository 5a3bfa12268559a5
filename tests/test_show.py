"""show: greedy episodes as a GIF, the GPI skill labels, and the command's errors."""

import dataclasses
import pathlib

import jax
import numpy as np
import pytest
from PIL import Image

from sfjax import run, tasks
from sfjax.envs import reacher
from sfjax.learning.agent import gpi_mask, make_agent
from sfjax.storage import stored
from sfjax.views import show

LIBRARY_DIR = pathlib.Path(__file__).parent.parent / "results" / "protocol-paper" / "library-d8"  # the paper run's d = 8 library


@pytest.fixture(scope="module")
def library():
    return stored.load_library(LIBRARY_DIR / "library", reacher.ENV)


def test_gif_has_a_frame_per_step_and_a_panel_per_task(library, tmp_path):
    drawn = show.show(library, tmp_path / "lib.gif", agents=["representation"], seed=1, tasks=[0, 3])
    gif = Image.open(tmp_path / "lib.gif")
    assert gif.n_frames == drawn["frames"] == reacher.ENV.episode_length
    assert gif.size == drawn["size"] and drawn["panels"] == 2
    first, last = np.asarray(gif.convert("RGB")), (gif.seek(gif.n_frames - 1), np.asarray(gif.convert("RGB")))[1]
    assert not np.array_equal(first, last)  # the arm moved


def test_skill_labels_are_the_argmax_of_the_gpi_values(library):
    """A fine-tuned agent (5 library skills + one new skill per task) on the goal tasks with a
    random w': each step's label is the skill of the largest allowed Psi_j(s, a)^T w, computed
    here from the successor features at the action GPI took."""
    goal = tasks.family("goal", reacher.ENV)
    cfg = dataclasses.replace(library.configs["representation"], train="finetune")
    agent = make_agent(cfg, reacher.ENV, library.tasks, tasks.num_tasks(goal))
    params = agent.new_skills(jax.tree.map(lambda x: x[0], library.params["representation"]))
    noise = lambda x, k: x + 0.05 * jax.random.normal(k, x.shape)  # the new skills no longer copies of skill 0
    leaves, tree = jax.tree.flatten(params["psi_new"])
    psi_new = tree.unflatten([noise(x, k) for x, k in zip(leaves, jax.random.split(jax.random.key(3), len(leaves)))])
    params = {**params, "psi_new": psi_new, "w": jax.random.normal(jax.random.key(1), (8, agent.d))}
    mask = gpi_mask(agent)
    obs, _, _, skill = map(np.asarray, show.greedy_episodes(agent, params, mask, goal, jax.random.key(2)))
    for task in range(8):
        psi = np.asarray(agent.successor_features(params, obs[task, :-1]))  # (T, heads, K, d)
        q = np.where(np.asarray(mask[task])[None, :, None], psi @ np.asarray(params["w"][task]), -np.inf)
        action = q.max(1).argmax(1)
        np.testing.assert_array_equal(skill[task], q[np.arange(len(action)), :, action].argmax(1))
    assert len(np.unique(skill)) > 1 and skill.max() >= agent.num_skills  # library and new skills both act


@pytest.mark.parametrize("argv, message", [
    (["show", "--library", "{tmp}/nowhere"], "no run folder at"),
    (["show", "--library", "{tmp}/file"], "is a file; pass a library's run folder"),
    (["show", "--library", "{tmp}/transfer"], "is a transfer's run folder, not a library's: pass it as --transfer"),
    (["show", "--library", "{tmp}/unfinished"], "is unfinished (its training stopped before the end): continue it "
                                                "with `python -m sfjax.run library --resume"),
    (["show", "--transfer", str(LIBRARY_DIR)], "is a library's run folder, not a transfer's: pass it as --library"),
    (["show", "--library", str(LIBRARY_DIR), "--out", "/proc/x.gif"], "cannot write /proc/x.gif"),
    (["show", "--library", str(LIBRARY_DIR), "--out", "{tmp}"], "is a folder; name the file to write"),
    (["show", "--library", str(LIBRARY_DIR), "--agent", "dqn"], "unknown agent dqn"),
    (["show", "--library", str(LIBRARY_DIR), "--seed", "10"], "seed 10 out of range"),
    (["show", "--library", str(LIBRARY_DIR), "--family", "speed"], "need --transfer"),
    (["show", "--transfer", "{tmp}/nowhere", "--goal", "0.5,0"], "out of reach"),
    (["show", "--transfer", "{tmp}/nowhere"], "no finished transfer in"),
])
def test_show_errors_exit_2_with_one_line(argv, message, tmp_path, capsys):
    (tmp_path / "file").write_text("")
    (tmp_path / "transfer" / "params").mkdir(parents=True)
    (tmp_path / "unfinished" / "state").mkdir(parents=True)
    assert run.main([a.replace("{tmp}", str(tmp_path)) for a in argv]) == 2
    err = capsys.readouterr().err.strip()
    assert message in err and len(err.splitlines()) == 1, err


def test_show_writes_beside_the_runs_own_gif(monkeypatch, tmp_path):
    """show's default GIF is show-seedN.gif in the run folder: the show.gif the library's own command
    drew stays (the drawing stubbed; a copy of the committed library, which the check of the output
    folder writes into)."""
    import shutil

    from sfjax.views import show as show_module

    shutil.copytree(LIBRARY_DIR / "library", tmp_path / "run" / "library")
    drawn = []
    monkeypatch.setattr(show_module, "show", lambda library, path, *a: drawn.append(path) or {"panels": 1, "frames": 1})
    assert run.main(["show", "--library", str(tmp_path / "run"), "--seed", "1"]) == 0
    assert drawn == [tmp_path / "run" / "show-seed1.gif"]
