import json
import re

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from sfjax import run, tasks
from sfjax.config import Config
from sfjax.envs import reacher
from sfjax.learning.agent import make_agent
from sfjax.loop import rollout
from sfjax.storage import layout, stored
from sfjax.phases import figures

CFG = Config(d=8, hidden=16, aux_hidden=8)
LIB = tasks.family("library", reacher.ENV)
AGENT = make_agent(CFG, reacher.ENV, LIB, 5)


@pytest.fixture(scope="module")
def untrained_library(tmp_path_factory):
    """A d = 8 library of untrained networks, through the real save and load."""
    path = tmp_path_factory.mktemp("lib") / "library-d8"
    stacked = lambda key: jax.tree.map(lambda *x: np.stack(x), *[AGENT.init_params(k) for k in jax.random.split(key, 2)])
    params = {"representation": stacked(jax.random.PRNGKey(0)), "no-aux": stacked(jax.random.PRNGKey(1))}
    stored.save(path / "library", stored.Library(params, {a: CFG for a in params}, 2, "library", LIB))
    return path


def test_sweep_holds_other_variables_at_s0():
    for var in range(4):
        states = figures.sweep_states(reacher.ENV, var, 11)
        others = np.delete(states, var, axis=1)
        np.testing.assert_array_equal(others, 0.0)
        assert states[0, var] == reacher.ENV.state_ranges[var][0] and states[-1, var] == reacher.ENV.state_ranges[var][1]


def test_distance_matrices_are_symmetric_with_zero_diagonal():
    params = AGENT.init_params(jax.random.PRNGKey(3))
    states = jax.random.normal(jax.random.PRNGKey(4), (50, 4))
    one_seed = lambda tree: jax.tree.map(lambda x: x[None], tree)
    for dist in figures.action_distances(AGENT, one_seed(params), one_seed(states)).values():
        dist = np.asarray(dist[0])
        assert dist.shape == (reacher.NUM_ACTIONS, reacher.NUM_ACTIONS)
        np.testing.assert_allclose(dist, dist.T, atol=1e-7)
        np.testing.assert_array_equal(np.diag(dist), 0.0)
        i, j = figures.most_distant_pair(dist)
        assert i < j and dist[i, j] == dist.max()


def test_distance_readings_on_features_with_a_known_answer():
    """Two states, two actions: phi(s, a1) - phi(s, a0) = (0.3, 0.4), then (0.6, 0.8)."""
    phi = np.zeros((2, 2, 2), np.float32)
    phi[0, 1], phi[1, 1] = [0.3, 0.4], [0.6, 0.8]
    dist = jax.device_get(figures.readings(jnp.asarray(phi)))
    expected = {"mean_abs": (0.35 + 0.7) / 2, "euclidean": (0.5 + 1.0) / 2, "max_feature": (0.4 + 0.8) / 2}
    assert set(dist) == set(expected)
    for reading, value in expected.items():
        np.testing.assert_allclose(dist[reading], [[0.0, value], [value, 0.0]], rtol=1e-6, err_msg=reading)


def test_figures_run_on_an_untrained_library_and_write_their_files(untrained_library):
    out = untrained_library / "figures"
    data = figures.make_figures(stored.load_library(untrained_library / "library", reacher.ENV), layout.Run(untrained_library),
                                seed=1, distance_episodes=4)
    for name in ("figure5.png", "figure6.png", "figures.json"):
        assert (out / name).stat().st_size > 1000
    assert data["representation"]["distance_states"] == 4 * reacher.EPISODE_LENGTH
    assert len(data["no-aux"]["trajectory_reward_true"]) == reacher.EPISODE_LENGTH
    assert np.asarray(data["representation"]["task_vector"]).shape == (8,)
    # the drawn seed's distances are over the states its own key draws, as if rolled out alone
    library = stored.load_library(untrained_library / "library", reacher.ENV)
    alone = rollout.random_transitions(reacher.ENV, figures.figure_keys(0, 2)[0][1], 4)
    seed_1 = jax.tree.map(lambda x: x[1:2], library.params["representation"])
    expected = figures.action_distances(AGENT, seed_1, alone.obs[None])
    for reading, dist in data["representation"]["action_distances"].items():
        np.testing.assert_allclose(dist, expected[reading][0], rtol=1e-5, err_msg=reading)
    summary = json.loads((out / "figures.json").read_text())["over_seeds"]["no-aux"]
    assert set(summary) == set(figures.READINGS)
    for reading in summary.values():
        assert reading["seeds"] == 2 and sum(reading["most_distant_pairs"].values()) == 2
        assert reading["largest_mean"] > 0 and np.isfinite(reading["largest_ci95"])
        assert reading["largest_mean"] == pytest.approx(np.mean(reading["largest_per_seed"]))
        assert {p: reading["pair_per_seed"].count(p) for p in reading["pair_per_seed"]} == reading["most_distant_pairs"]
    seed_1_pair = "a{}/a{}".format(*data["no-aux"]["most_distant_pair"])
    assert summary["mean_abs"]["pair_per_seed"][1] == seed_1_pair  # the drawn seed's own pair


def test_figures_default_to_the_paper_library_else_one_with_both_agents(tmp_path):
    from sfjax import api
    from sfjax.storage import files

    def library(name, agents):
        (tmp_path / name).mkdir()
        files.write_json(tmp_path / name / "run.json", {"command": "library", "settings": {"agents": agents}})

    library("library-d16", ["reward"])
    assert api.figures_library(tmp_path) == tmp_path / "library-d8"  # none draws: the paper's is named missing
    library("library-d32", ["representation", "reward", "attached", "no-aux"])  # the main job's
    assert api.figures_library(tmp_path) == tmp_path / "library-d32"
    library("library-d8", ["representation", "no-aux"])
    assert api.figures_library(tmp_path) == tmp_path / "library-d8"


def test_figures_command_names_the_missing_library(tmp_path, capsys):
    """The paper's d = 8 library with its cost, and a cheaper one that the figures accept."""
    assert run.main(["figures", "--out", str(tmp_path)]) == 2
    err = capsys.readouterr().err
    paper, cheap = re.findall(r"`(python -m sfjax.run library [^`]*)`", err)
    assert "--preset paper" in paper and "over an hour" in err and "minutes" in err
    args = run.build_parser().parse_args(cheap.split()[3:])
    assert args.d == 8 and set(args.agents.split(",")) == {"representation", "no-aux"} and args.preset == "quick"
