"""The learner's seam: make_train runs on an env value of another shape (a stub, no MJX)."""

import dataclasses

import jax
import numpy as np
import pytest

from sfjax import config, tasks
from sfjax.config import AgentId, Config
from sfjax.learning import networks
from sfjax.loop import driver, progress
from sfjax.loop import compiled
from sfjax.loop.phase import make_train

from stubs import CFG, LIB, NUM_ACTIONS, OBS_DIM, STUB, T


def test_one_chunk_on_a_stub_env_of_another_shape():
    groups = compiled.groups_by_config({AgentId("representation"): CFG}, lambda c: make_train(c, STUB, LIB, LIB, "own"))
    (state,), ((out,),), _ = driver.run_phase(groups, [driver.train_keys(1, 1)], progress=False)
    data = jax.tree.map(lambda x: np.asarray(x[0, 0]), state.buffer.data)
    assert data.obs.shape == (50, OBS_DIM) and state.params["phi"]["params"]["MLP_0"]["Dense_2"]["bias"].shape == (1, 1, NUM_ACTIONS * CFG.d)
    assert set(data.action.tolist()) <= set(range(NUM_ACTIONS)) and len(set(data.action.tolist())) > 1
    np.testing.assert_allclose(data.next_obs - data.obs, 0.01 * np.eye(OBS_DIM)[data.action], atol=1e-6)
    # rewards read the stub's quantities: goal distance of obs[:2], speed of obs[4:6]
    goal = 1 - np.linalg.norm(data.next_obs[:, :2] - np.array([0.1, 0.05]), axis=-1)
    speed = data.next_obs[:, 4] - data.next_obs[:, 5]
    np.testing.assert_allclose(data.reward, np.where(data.task == 0, goal, speed), atol=1e-6)
    assert out.episode_return.shape == (1, 5) and out.eval_return.shape == (1, 1, 2)
    assert np.all(np.isfinite(out.losses)) and np.all(out.losses[0, -1] > 0)


def test_cadences_must_be_whole_episodes_of_the_env():
    with pytest.raises(ValueError, match="eval_every .* multiple of the episode length 10"):
        make_train(Config(steps=55, eval_every=55), STUB, LIB, LIB, "own")
    with pytest.raises(ValueError, match="unknown skill mask 'all'"):
        make_train(CFG, STUB, LIB, LIB, "all")


def three_agents_in_two_groups() -> list[compiled.Group]:
    """Two learnt-feature variants in one group, reward features in another, on the stub env."""
    configs = config.agent_configs(CFG, ["representation", "no-aux", "reward"])  # each agent's loss weights
    return compiled.groups_by_config({AgentId(a): c for a, c in configs.items()}, lambda c: make_train(c, STUB, LIB, LIB, "own"))


def test_groups_in_one_program_learn_as_each_group_alone():
    """Two groups of different configs in one program (one batched env step) give each agent what
    its group gives run alone: the same episodes, the same losses."""
    groups = three_agents_in_two_groups()
    assert [[a.name for a in g.agents] for g in groups] == [["representation", "no-aux"], ["reward"]]
    keys = [driver.train_keys(2, len(g.agents)) for g in groups]
    _, together, _ = driver.run_phase(groups, keys, progress=False)
    for g, k, both in zip(groups, keys, together):
        _, (alone,), _ = driver.run_phase([g], [k], progress=False)
        for b, a in zip(both, alone, strict=True):
            np.testing.assert_array_equal(b.episode_return, a.episode_return)
            np.testing.assert_array_equal(b.eval_return, a.eval_return)
            np.testing.assert_allclose(b.losses, a.losses, rtol=1e-5)
    assert not np.allclose(together[0][0].losses, together[0][1].losses)  # the weights differ by variant


def test_groups_on_other_tasks_merge_into_one_and_learn_as_apart():
    """Two groups of one config on two task families of one shape, merged into one group (the
    tasks become data of each variant), give what each gives apart."""
    other = tasks.stack([tasks.goal_task(-0.05, 0.1), tasks.speed_task(-1, 0)])
    apart = [compiled.groups_by_config({AgentId("representation", run=run): CFG},
                                         lambda c, f=f: make_train(c, STUB, LIB, f, "own"))[0]
             for f, run in ((LIB, ""), (other, "other"))]
    (merged,) = compiled.merge_groups(apart)
    assert merged.agents == [AgentId("representation"), AgentId("representation", run="other")]
    _, (both,), _ = driver.run_phase([merged], [driver.train_keys(2, 2)], progress=False)
    for v, g in enumerate(apart):
        _, ((alone,),), _ = driver.run_phase([g], [driver.train_keys(2, 1)], progress=False)
        np.testing.assert_array_equal(both[v].episode_return, alone.episode_return)
        np.testing.assert_array_equal(both[v].eval_return, alone.eval_return)
        np.testing.assert_allclose(both[v].losses, alone.losses, rtol=1e-5)
    assert not np.allclose(both[0].episode_return, both[1].episode_return)  # other rewards, other returns


def test_phases_are_values_so_jits_own_cache_serves_one_built_again():
    """Phases built again from equal configs, env, skills and mask are equal (and hash alike), so
    jit's cache serves their program: a second run of rebuilt groups compiles nothing; another
    config, skill mask or reward-feature library is another phase."""
    build = lambda cfg=CFG, mask="own", lib=LIB: make_train(cfg, STUB, lib, lib, mask)
    assert build() == build() and hash(build()) == hash(build())
    assert build() != build(dataclasses.replace(CFG, batch_size=16)) and build() != build(mask="gpi")
    other = tasks.stack([tasks.goal_task(-0.05, 0.1), tasks.speed_task(-1, 0)])
    reward = dataclasses.replace(CFG, features="reward")
    assert build(reward) != build(reward, lib=other)  # reward features are the library's rewards
    assert build() == build(lib=other)  # learnt features read its size alone
    groups = lambda: compiled.groups_by_config({AgentId("representation"): CFG}, lambda c: build(c))
    driver.run_phase(groups(), [driver.train_keys(1, 1)], progress=False)
    sizes = compiled.chunk._cache_size(), compiled.init._cache_size()
    driver.run_phase(groups(), [driver.train_keys(1, 1)], progress=False)
    assert (compiled.chunk._cache_size(), compiled.init._cache_size()) == sizes


def test_a_phase_times_its_compile_apart_from_its_chunks():
    """compile_s is the phase's time tracing, lowering and compiling its programs, named in
    ``compiles``; a second run, whose programs jit's cache serves, compiles neither again."""
    cfg = dataclasses.replace(CFG, batch_size=12)  # a program no other test compiles
    groups = lambda: compiled.groups_by_config({AgentId("representation"): cfg}, lambda c: make_train(c, STUB, LIB, LIB, "own"))
    _, ((first,),), _ = driver.run_phase(groups(), [driver.train_keys(1, 1)], progress=False)
    assert {"init", "chunk"} <= set(first.timing.compiles)
    assert 0 < first.timing.compiles["chunk"] < first.timing.compile_s
    _, ((again,),), _ = driver.run_phase(groups(), [driver.train_keys(1, 1)], progress=False)
    assert not {"init", "chunk"} & set(again.timing.compiles)
    assert again.timing.compile_s < first.timing.compile_s


def test_a_fast_compile_config_runs_its_chunk_from_the_level_1_program():
    """Config.fast_compile (the tiny preset's) routes a phase's chunk to the program compiled by
    LLVM at level 1: the same run up to float32 rounding (the same tasks drawn, the random warm-up
    episodes' returns alike); phases that disagree on it refuse to share a program."""
    fast = dataclasses.replace(CFG, fast_compile=True)
    groups = lambda cfg: compiled.groups_by_config({AgentId("representation"): cfg},
                                                   lambda c: make_train(c, STUB, LIB, LIB, "own"))
    before = compiled.fast_chunk._cache_size(), compiled.chunk._cache_size()
    _, ((quick,),), _ = driver.run_phase(groups(fast), [driver.train_keys(1, 1)], progress=False)
    assert (compiled.fast_chunk._cache_size(), compiled.chunk._cache_size()) == (before[0] + 1, before[1])
    _, ((default,),), _ = driver.run_phase(groups(CFG), [driver.train_keys(1, 1)], progress=False)
    np.testing.assert_array_equal(quick.episode_task, default.episode_task)
    warmup = CFG.learning_starts // T  # episodes of uniformly random actions, before any update
    np.testing.assert_allclose(quick.episode_return[:, :warmup], default.episode_return[:, :warmup], rtol=1e-5)
    assert np.all(np.isfinite(quick.losses)) and np.all(np.isfinite(quick.eval_return))
    with pytest.raises(ValueError, match="fast_compile"):
        compiled.make_program((groups(fast)[0].phase, groups(CFG)[0].phase))


def test_compile_time_counts_nested_spans_once():
    from sfjax.loop import compile_time

    spans = compile_time.CompileTime(spans=[(0.0, 2.0), (1.0, 1.5), (1.5, 3.0), (5.0, 6.0)])
    assert spans.seconds == 4.0


def test_groups_merge_across_libraries_only_where_the_features_ignore_their_rewards():
    """Learnt features use a library's size alone, so learners of two libraries of one shape (say
    the learners from scratch of two families) merge; reward features are those rewards, so
    reward-feature agents of two libraries stay apart."""
    other = tasks.stack([tasks.goal_task(-0.05, 0.1), tasks.speed_task(-1, 0)])
    apart = lambda cfg: [compiled.groups_by_config({AgentId("representation", run=run): cfg},
                                                     lambda c: make_train(c, STUB, lib, lib, "own"))[0]
                         for lib, run in ((LIB, ""), (other, "other"))]
    assert len(compiled.merge_groups(apart(dataclasses.replace(CFG, features="reward")))) == 2
    (merged,) = compiled.merge_groups(apart(CFG))
    _, (both,), _ = driver.run_phase([merged], [driver.train_keys(1, 2)], progress=False)
    for v, g in enumerate(apart(CFG)):
        _, ((alone,),), _ = driver.run_phase([g], [driver.train_keys(1, 1)], progress=False)
        np.testing.assert_array_equal(both[v].episode_return, alone.episode_return)
        np.testing.assert_allclose(both[v].losses, alone.losses, rtol=1e-5)


def test_a_shared_progress_bar_advances_by_each_phase():
    import io

    from tqdm import tqdm

    groups = compiled.groups_by_config({AgentId("representation"): CFG}, lambda c: make_train(c, STUB, LIB, LIB, "own"))
    with tqdm(total=2 * CFG.steps, file=io.StringIO()) as bar:
        for _ in range(2):
            driver.run_phase(groups, [driver.train_keys(1, 1)], progress=bar)
        assert bar.n == 2 * CFG.steps


def test_a_stop_asked_for_in_the_last_chunk_is_not_ignored():
    """The signal lands as the phase's last chunk ends (the display's update sends it): the phase
    stops with Interrupted, where it once returned as if none had come."""
    import io
    import os
    import signal

    from tqdm import tqdm

    class Signalling(tqdm):
        def update(self, n=1):
            if n:  # not the phase's update by the steps it resumed at (none)
                os.kill(os.getpid(), signal.SIGTERM)
            return super().update(n)

    groups = compiled.groups_by_config({AgentId("representation"): CFG}, lambda c: make_train(c, STUB, LIB, LIB, "own"))
    with Signalling(total=CFG.steps, file=io.StringIO()) as bar, pytest.raises(driver.Interrupted, match="SIGTERM at step 50"):
        driver.run_phase(groups, [driver.train_keys(1, 1)], progress=bar)
    assert signal.getsignal(signal.SIGTERM) is signal.SIG_DFL  # the phase's handler is gone


def test_lines_progress_prints_one_line_an_evaluation_period(capsys):
    """For log files: a newline-ended line at the start and after each chunk, with its steps and
    rate; no carriage returns."""
    cfg = dataclasses.replace(CFG, steps=2 * CFG.eval_every)
    groups = compiled.groups_by_config({AgentId("representation"): cfg}, lambda c: make_train(c, STUB, LIB, LIB, "own"))
    driver.run_phase(groups, [driver.train_keys(1, 1)], desc="lib", progress="lines")
    err = capsys.readouterr().err
    assert "\r" not in err
    lines = [line for line in err.splitlines() if "compiling" not in line]  # a compile over 30 s adds some
    assert [line.split(":")[0] for line in lines] == ["lib"] * 3
    assert [line.split()[1] for line in lines] == ["0/100", "50/100", "100/100"]
    assert all("agent_steps_s=" in line and "eval=" in line for line in lines[1:])
    with pytest.raises(ValueError, match="progress must be one of bar, lines, off"):
        driver.run_phase(groups, [driver.train_keys(1, 1)], progress="verbose")


def test_the_display_says_it_is_compiling_before_the_first_chunk(monkeypatch, capsys):
    """The bar's status while the program compiles, and a line in a log while a compile takes long
    (here a compile slowed by 0.3 s, a line every 0.05 s)."""
    import io
    import time

    from tqdm import tqdm

    groups = compiled.groups_by_config({AgentId("representation"): CFG}, lambda c: make_train(c, STUB, LIB, LIB, "own"))
    out = io.StringIO()
    with tqdm(total=CFG.steps, file=out) as bar:
        driver.run_phase(groups, [driver.train_keys(1, 1)], progress=bar)
    assert "compiling the program: 0 s" in out.getvalue()
    chunk = compiled.chunk

    class Slow:  # the chunk, each call 0.3 s longer
        trace = staticmethod(chunk.trace)

        def __call__(self, *args):
            return time.sleep(0.3) or chunk(*args)

    monkeypatch.setattr(compiled, "chunk_of", lambda phases: Slow())
    monkeypatch.setattr(progress, "LINES_EVERY_S", 0.05)
    driver.run_phase(groups, [driver.train_keys(1, 1)], desc="lib", progress="lines")
    assert "lib: compiling the program: 0 s" in capsys.readouterr().err


def test_lines_tell_the_last_periods_rate():
    """A line's rate is that of the steps since the line before (a 10-step period of 10 s after one
    of 1 s reads 1 step/s), not an average that a slow first chunk keeps low."""
    import io

    now = [0.0]
    out = io.StringIO()
    bar = progress.display("lines", total=20, unit="step", file=out)
    bar.start_t = bar.last_print_t = 0.0
    bar._time = lambda: now[0]  # tqdm's own clock, replaced for a deterministic rate
    for t in (1.0, 11.0):
        now[0] = t
        bar.update(10)
    lines = out.getvalue().splitlines()
    assert ["10.00step/s" in lines[1], "1.00step/s" in lines[2]] == [True, True], lines


def test_the_trace_is_the_final_evaluations_greedy_episode_explained():
    """Seed 0's trace of each task is the last evaluation's greedy episode (one an evaluation
    here, so its return is the recorded one), acted greedily by the final parameters, with phi^T w
    and the GPI skill at each step; -1 labels where a task may use its own skill only."""
    cfg = dataclasses.replace(CFG, eval_episodes=1)
    gpi = np.ones((2, 2), bool)
    groups = compiled.groups_by_config({AgentId("representation"): cfg}, lambda c: make_train(c, STUB, LIB, LIB, "gpi"))
    (state,), ((out,),), (trace,) = driver.run_phase(groups, [driver.train_keys(2, 1)], progress=False)
    obs, reward, predicted, skill = (np.asarray(x[0]) for x in trace)
    assert obs.shape == (2, T + 1, OBS_DIM) and reward.shape == predicted.shape == skill.shape == (2, T)
    np.testing.assert_allclose(reward.sum(-1), out.eval_return[0, -1], rtol=1e-5)
    actions = np.argmax((obs[:, 1:] - obs[:, :-1]) / 0.01, -1)  # the stub's action a moves coordinate a
    agent, params = groups[0].phase.agent, jax.tree.map(lambda x: x[0, 0], state.params)
    for task in range(2):
        q = np.asarray(networks.skill_values(agent.successor_features(params, obs[task, :-1]), params["w"][task], gpi[task]))
        np.testing.assert_array_equal(actions[task], q.max(1).argmax(-1))
        np.testing.assert_array_equal(skill[task], q[np.arange(T), :, actions[task]].argmax(-1))
        phi = np.asarray(agent.features(params, obs[task, :-1]))[np.arange(T), actions[task]]
        np.testing.assert_allclose(predicted[task], phi @ np.asarray(params["w"][task]), rtol=1e-4, atol=1e-6)
    own = compiled.groups_by_config({AgentId("representation"): cfg}, lambda c: make_train(c, STUB, LIB, LIB, "own"))
    _, _, (trace,) = driver.run_phase(own, [driver.train_keys(1, 1)], progress=False)
    assert np.all(np.asarray(trace.skill) == -1)


@pytest.mark.slow
def test_a_library_and_a_transfer_run_on_the_stub_env_through_the_commands_drivers(tmp_path):
    """run_library and run_transfer take the env as a value: on the stub (6-dimensional states, 5
    actions, 10-step episodes) a library trains, is stored, loads back in that env and transfers."""
    from sfjax.phases import library, transfer
    from sfjax.storage import stored

    cfg = dataclasses.replace(CFG, steps=100, eval_every=50)
    library.run_library(cfg, ["representation"], 1, tmp_path / "lib", STUB, progress=False)
    lib = stored.run_library(tmp_path / "lib", STUB)
    assert lib.env is STUB
    phi = lib.params["representation"]["phi"]["params"]["MLP_0"]
    assert phi["Dense_0"]["kernel"].shape == (1, OBS_DIM, CFG.hidden) and phi["Dense_2"]["bias"].shape == (1, NUM_ACTIONS * CFG.d)
    family = tasks.TaskSet("stub", tasks.stack([tasks.speed_task(1.0, 0.0), tasks.goal_task(0.05, 0.0)]), ["s0", "s1"])
    result = transfer.run_transfer(lib, family, tmp_path / "transfer", dict(steps=2_000, finetune=True), progress=False)
    by_agent = result.metrics
    assert {a.name for a in by_agent} == {"representation", "representation fine-tuned", config.SCRATCH}
    for m in by_agent.values():
        assert m.eval_return.shape == (1, 2, 2) and np.isfinite(m.eval_return).all()
        assert m.episode_return.shape == (1, 2_000 // T)
    assert set(result.traces) == set(by_agent)  # seed 0's final greedy episodes, for show.gif
    agents = transfer.load_transferred(tmp_path / "transfer", STUB)
    assert agents.env is STUB and agents.task_names == ["s0", "s1"]
