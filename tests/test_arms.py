"""Arms of the user's choosing: --model and --arm build the env, every run records its arm, a
library loads in the arm it was trained on and transfers to another (across dynamics)."""

import shutil

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from sfjax import api, run
from sfjax.envs import arm_models, reacher
from sfjax.storage import files, layout, metrics


def edited_copy(tmp_path, old: str, new: str):
    xml = reacher.XML_PATH.read_text()
    assert old in xml
    path = tmp_path / "arm.xml"
    path.write_text(xml.replace(old, new))
    return path


def final_obs(env, actions: int = 9):
    """Where 64 arms from random starts are after each action in turn: every constant of the
    step shows in the float32 bits of its states."""
    states = jax.vmap(env.reset)(jax.random.split(jax.random.key(0), 64))
    step = jax.jit(jax.vmap(env.step))
    for a in range(actions):
        states = step(states, jnp.full(64, a))
    return np.asarray(states.obs)


def test_the_default_arm_is_the_bundled_reacher_and_its_record_builds_it_again():
    assert api.make_env() is reacher.ENV and reacher.ENV.name == ""
    assert reacher.env_of(reacher.ENV.arm) is reacher.ENV
    edited = api.make_env(gear=100)
    assert reacher.env_of(edited.arm) is edited and edited.name == "gear100"


def test_an_edit_to_the_arms_own_values_steps_bit_for_bit_as_the_default_arm():
    same = api.make_env(gear=200, damping=1, armature=1, elbow_limit=3)
    assert same is not reacher.ENV and same.arm["constants"] == reacher.ENV.arm["constants"]
    np.testing.assert_array_equal(final_obs(same), final_obs(reacher.ENV))


@pytest.mark.parametrize("edits, old, new", [
    ({"gear": 100}, 'gear="200.0"', 'gear="100"'),
    ({"damping": 5, "armature": 0.5}, 'armature="1" damping="1"', 'armature="0.5" damping="5"'),
    ({"elbow_limit": 2}, 'range="-3.0 3.0"', 'range="-2 2"'),
], ids=["gear", "damping-armature", "elbow_limit"])
def test_an_edit_equals_the_same_edit_of_a_copy_of_the_model(tmp_path, edits, old, new):
    by_edit, by_file = api.make_env(**edits), api.make_env(edited_copy(tmp_path, old, new))
    assert by_edit.arm["constants"] == by_file.arm["constants"] != reacher.ENV.arm["constants"]
    assert by_file.name == "model-arm" and by_file.arm["model"].endswith("arm.xml")


def test_length_and_mass_edits_change_what_they_name_and_the_goals_follow_the_reach():
    xml = reacher.XML_PATH.read_text()
    model = arm_models.compiled(xml, arm_models.check_edits({"forearm_mass": 0.08, "forearm_length": 0.2}), "x")
    forearm = arm_models.link_bodies(model, model.jnt_bodyid[1])
    assert abs(model.body_mass[forearm].sum() - 0.08) < 1e-12
    env = api.make_env(forearm_length=0.2, upper_length=0.15)
    np.testing.assert_allclose(env.link_lengths, (0.15, 0.2), rtol=1e-6)
    lo, hi = env.reach
    assert abs(hi - 0.35) < 1e-6
    for name, radius, _, _ in env.goal_rings:  # each ring keeps its place in the reachable annulus
        default = dict((n, r) for n, r, _, _ in reacher.ENV.goal_rings)[name]
        (lo0, hi0) = reacher.ENV.reach
        assert lo < radius < hi and abs((radius - lo) / (hi - lo) - (default - lo0) / (hi0 - lo0)) < 1e-9
    heavier = api.make_env(forearm_mass=0.08)
    assert heavier.arm["constants"]["elbow_inertia"] > reacher.ENV.arm["constants"]["elbow_inertia"]
    assert not np.array_equal(final_obs(heavier, 3), final_obs(reacher.ENV, 3))


@pytest.mark.parametrize("argv, message", [
    (["--arm", "gear=0"], "--arm gear=0: must be above 0"),
    (["--arm", "damping=-1"], "--arm damping=-1: must be at least 0"),
    (["--arm", "gear=nan"], "--arm gear=nan: a finite number expected"),
    (["--arm", "gear=inf"], "--arm gear=inf: a finite number expected"),
    (["--arm", "mass=1"], "--arm mass: no such arm field; fields: upper_length"),
    (["--arm", "gear"], "--arm needs FIELD=VALUE"),
    (["--arm", "gear=1", "--arm", "gear=2"], "--arm gear is given twice"),
    (["--arm", "gear=x"], "--arm gear=x: a number expected"),
    (["--model", "no-such.xml"], "cannot read the arm model no-such.xml"),
])
def test_bad_arms_exit_2_naming_the_problem_before_anything_compiles(argv, message, tmp_path, capsys):
    assert run.main(["library", "--preset", "tiny", "--out", str(tmp_path), *argv]) == 2
    err = capsys.readouterr().err
    assert message in err and len(err.strip().splitlines()) == 1
    assert not any(tmp_path.iterdir())


@pytest.mark.parametrize("old, new, why", [
    ('integrator="RK4"', 'integrator="Euler"', "its integrator is not RK4"),
    ('<geom contype="0"', '<geom contype="1"', "geoms that can collide"),
    ('<option gravity', '<option nothing', "cannot read the arm model"),
])
def test_a_model_the_closed_form_cannot_represent_is_refused_in_one_line(tmp_path, capsys, old, new, why):
    model = edited_copy(tmp_path, old, new)
    assert run.main(["transfer", "--family", "goal", "--library", str(tmp_path), "--model", str(model)]) == 2
    err = capsys.readouterr().err
    assert why in err and len(err.strip().splitlines()) == 1


def test_a_library_loads_in_the_arm_its_run_recorded_and_an_unrecorded_one_names_the_migration(
        tmp_path, library_reference):
    folder = tmp_path / "library-d32-gear100"
    shutil.copytree(library_reference / "library-d32", folder, ignore=shutil.ignore_patterns(".lock"))
    run_ = layout.Run(folder)
    assert files.read_json(run_.metrics)["arm"] == reacher.ENV.arm  # what library runs record
    header = files.read_json(run_.metrics)
    files.write_json(run_.metrics, {**header, "arm": api.make_env(gear=100).arm})
    loaded = api.load_library(folder)
    assert loaded.env is api.make_env(gear=100) and loaded.arm["edits"] == {"gear": 100.0}
    assert api.load_library(folder, reacher.ENV).env is reacher.ENV
    files.write_json(run_.metrics, {k: v for k, v in header.items() if k != "arm"})
    with pytest.raises(files.DamagedFile, match="records no arm.*migrate_results.py"):
        api.load_library(folder)


def test_a_transfer_across_dynamics_runs_on_the_new_arm_and_records_both(tmp_path, library_reference):
    result = api.transfer(library_reference / "library-d32", "goal", steps=2_000, env=api.make_env(damping=5),
                          out=tmp_path, baselines=False, video=False, progress=False, log="none")
    assert result.path.name == "transfer-goal-d32-damping5"
    header = files.read_json(layout.Run(result.path).metrics)
    assert header["arm"]["edits"] == {"damping": 5.0} and header["library_arm"] == reacher.ENV.arm
    assert files.read_json(layout.Run(result.path).marker)["settings"]["arm"]["edits"] == {"damping": 5.0}
    assert api.load_transfer(result.path).env is api.make_env(damping=5)
    assert np.all(np.isfinite(result.metrics[api.AgentId("representation", "gpi")].eval_return))


def test_a_random_arm_draws_each_episodes_arm_from_its_combinations_and_steps_in_it():
    env = api.make_env(random={"gear": [100, 400], "damping": [1, 5]}, armature=0.5)
    assert env.name == "armature0.5-random-gear100,400-damping1,5" and reacher.env_of(env.arm) is env
    states = jax.vmap(env.reset)(jax.random.split(jax.random.key(1), 256))
    drawn = {(float(g[0, 0]), float(d[0])) for g, d in zip(states.arm.gear, states.arm.damping)}
    assert drawn == {(100.0, 1.0), (100.0, 5.0), (400.0, 1.0), (400.0, 5.0)}
    moved = jax.vmap(env.step)(states, jnp.full(256, 1))  # every state steps in the arm it carries
    for i in (0, 1, 2):
        one = api.make_env(gear=float(states.arm.gear[i, 0, 0]), damping=float(states.arm.damping[i, 0]), armature=0.5)
        alone = one.step(jax.tree.map(lambda x: x[i], states).replace(arm=None), jnp.int32(1))
        np.testing.assert_allclose(moved.obs[i], alone.obs, rtol=1e-6, atol=1e-7)


@pytest.mark.parametrize("argv, message", [
    (["--random-arm", "forearm_length=0.1,0.2"], "arms of one program may not change the arm's reach"),
    (["--random-arm", "gear=100"], "two or more distinct values expected"),
    (["--random-arm", "gear=100,-1"], "--arm gear=-1: must be above 0"),
])
def test_bad_random_arms_exit_2(argv, message, tmp_path, capsys):
    assert run.main(["library", "--preset", "tiny", "--out", str(tmp_path), *argv]) == 2
    assert message in capsys.readouterr().err


def test_the_flags_a_run_records_build_its_arm_again(tmp_path):
    from sfjax.cli.parser import arm_env

    model = edited_copy(tmp_path, 'gear="200.0"', 'gear="150"')
    env = api.make_env(model, random={"damping": [1, 5]}, forearm_mass=0.0795870213)
    flags = arm_models.flags(env.arm)
    assert arm_env(run.build_parser().parse_args(["library", *flags])) is env
    assert arm_models.flags(reacher.ENV.arm) == []


ARM_SWEEP = ["sweep", "--preset", "tiny", "--seeds", "2", "--agents", "representation", "--progress", "off",
             "--log", "none", "--arm", "gear=100,400", "--arm", "damping=2", "--then", "transfer", "--family", "speed"]


@pytest.fixture(scope="module")
def arm_sweep(tmp_path_factory, monkeypatch_module):
    """``sweep --arm gear=100,400`` over damping 2, then each cell's speed transfer, the groups its
    programs trained kept."""
    from sfjax.phases import sweep

    trained, train_groups = [], sweep.driver.train_groups
    monkeypatch_module.setattr(sweep.driver, "train_groups", lambda groups, *a, **k: trained.append(groups) or
                               train_groups(groups, *a, **k))
    out = tmp_path_factory.mktemp("arm-sweep")
    assert run.main([*ARM_SWEEP, "--out", str(out)]) == 0
    return out / "sweep-gear-then-speed-damping2", trained


@pytest.fixture(scope="module")
def monkeypatch_module():
    with pytest.MonkeyPatch.context() as mp:
        yield mp


def test_a_swept_arm_is_data_on_the_variant_axis_of_one_program(arm_sweep):
    folder, trained = arm_sweep
    library, transfer = trained  # a program each: the library's, one group whose variants are the two arms
    (group,) = library
    assert [a.run for a in group.agents] == ["gear100", "gear400"]
    np.testing.assert_array_equal(group.dynamics.gear[:, 0, 0], [100.0, 400.0])
    np.testing.assert_array_equal(group.dynamics.damping[:, 0], [2.0, 2.0])
    for cell, gear in (("gear100", 100.0), ("gear400", 400.0)):  # each cell records its own arm
        assert files.read_json(folder / cell / "metrics.json")["arm"] == api.make_env(gear=gear, damping=2).arm
    assert api.load_library(folder / "gear400").env is api.make_env(gear=400, damping=2)
    returns = [metrics.read_metrics(folder / cell / "metrics.json")[api.AgentId("representation")].random_return
               for cell in ("gear100", "gear400")]
    assert not np.array_equal(*returns)  # the arms step apart
    for g in transfer:  # the cells' transfers, GPI and from scratch, in one program: each group has both arms
        assert sorted(a.run for a in g.agents) == ["gear100", "gear400"]
        np.testing.assert_array_equal(g.dynamics.gear[:, 0, 0], [100.0 if a.run == "gear100" else 400.0 for a in g.agents])
    for cell, gear in (("gear100", 100.0), ("gear400", 400.0)):
        header = files.read_json(folder / cell / "transfer-speed" / "metrics.json")
        assert header["arm"] == header["library_arm"] == api.make_env(gear=gear, damping=2).arm


def test_a_swept_arms_transfer_measures_its_skills_in_its_own_arm(arm_sweep):
    """The best-skill measurement of a cell's transfer, its arm data of a program of both cells,
    equals the same measurement with the arm folded in (one library a batch: the same width)."""
    from sfjax import tasks
    from sfjax.phases import measure

    folder, _ = arm_sweep
    for cell, gear in (("gear100", 100.0), ("gear400", 400.0)):
        env = api.make_env(gear=gear, damping=2)
        library = api.load_library(folder / cell)
        alone = measure.measure([], measure.skill_batches([("", library, tasks.named_family("speed", env).tasks)]),
                                library.first_seed, library.seeds)[api.AgentId("representation", "gpi")]
        swept = metrics.read_metrics(folder / cell / "transfer-speed" / "metrics.json")[api.AgentId("representation", "gpi")]
        np.testing.assert_array_equal(swept.measured.skill_returns, alone.skill_returns, err_msg=cell)


class Called(BaseException):
    """Raised by a stubbed API call, with what the command passed it."""


@pytest.mark.parametrize("command", ["transfer", "show", "figures"])
def test_arm_edits_of_a_command_that_reads_a_run_apply_over_the_arm_it_recorded(command, arm_sweep, monkeypatch, tmp_path):
    """``--arm damping=5`` on the gear 100 library edits its arm (gear 100, damping 5), not the
    bundled one; with --model, it edits that model's."""
    folder, _ = arm_sweep
    library = str(folder / "gear100")

    def called(*args, **kwargs):
        raise Called(kwargs.get("env", args[1] if len(args) > 1 else None))

    stubbed = {"transfer": "transfer", "show": "load_library", "figures": "figures"}[command]
    monkeypatch.setattr(api, stubbed, called)
    argv = {"transfer": ["--family", "speed", "--out", str(tmp_path)], "show": [], "figures": []}[command]
    with pytest.raises(Called) as found:
        run.main([command, "--library", library, "--arm", "damping=5", *argv])
    assert found.value.args[0] is api.make_env(gear=100, damping=5)
    with pytest.raises(Called) as found:
        run.main([command, "--library", library, "--model", str(reacher.XML_PATH), "--arm", "damping=5", *argv])
    assert found.value.args[0].arm["edits"] == {"damping": 5.0} and found.value.args[0].arm["model"] == str(reacher.XML_PATH)


def test_lockstep_episodes_in_given_dynamics_are_the_folded_arms_bit_for_bit():
    from sfjax.loop import rollout

    arms = [api.make_env(gear=100), api.make_env(damping=5)]
    keys = jax.random.split(jax.random.key(3), (2, 8))
    policy = jax.vmap(jax.vmap(rollout.random_policy(reacher.ENV)))
    dynamics = jax.tree.map(lambda *x: jnp.stack(x), *[e.dynamics for e in arms])
    (obs, _, _), = rollout.lockstep(reacher.ENV, [keys], [policy], 50, [rollout.step_transition],
                                     [rollout.per_episode(dynamics, 1, keys.shape)])
    for i, env in enumerate(arms):
        for j in (0, 7):
            alone, _, _ = rollout.rollout(env, keys[i, j], rollout.random_policy(env), 50)
            np.testing.assert_array_equal(obs[:, i, j], alone, err_msg=f"{env.name} episode {j}")


@pytest.mark.parametrize("cell, gear, agents", [("gear100", 100, "representation,no-aux"),
                                               ("gear400", 400, "no-aux,representation")])
def test_an_arm_cell_equals_its_arm_run_alone_in_a_program_as_wide_bit_for_bit(arm_sweep, tmp_path, cell, gear, agents):
    """The cell's arm is data where a lone run folds it into the program, and the env steps the
    same bits either way; the lone run has two variants (agents that differ by a loss weight), the
    cell's in the same place, since XLA vectorises a variant axis of 2 otherwise than one of 1."""
    folder, _ = arm_sweep
    assert run.main(["library", "--preset", "tiny", "--seeds", "2", "--agents", agents, "--arm", f"gear={gear}",
                     "--arm", "damping=2", "--progress", "off", "--log", "none", "--no-video", "--out", str(tmp_path)]) == 0
    alone = tmp_path / f"library-d32-gear{gear}-damping2"
    a = metrics.read_metrics(folder / cell / "metrics.json")[api.AgentId("representation")]
    b = metrics.read_metrics(alone / "metrics.json")[api.AgentId("representation")]
    for field in ("episode_return", "losses", "eval_return", "random_return"):
        np.testing.assert_array_equal(getattr(a, field), getattr(b, field), err_msg=f"{cell} {field}")
    jax.tree.map(np.testing.assert_array_equal, api.load_library(folder / cell).params["representation"],
                 api.load_library(alone).params["representation"])


@pytest.mark.parametrize("argv, message", [
    (["--arm", "upper_length=0.1,0.2"], "--arm upper_length: arms of one program may not change the arm's reach"),
    (["--arm", "gear=100,400", "--random-arm", "damping=1,5"], "this env's arm is not one a sweep can vary"),
    (["--arm", "gear=100", "--arm", "gear=200,400"], "--arm gear is given twice"),
    (["--arm", "gear=100,100"], "two or more distinct values expected"),
    (["--arm", "gear=100"], "at least one field to sweep"),
])
def test_bad_swept_arms_exit_2_before_anything_compiles(argv, message, tmp_path, capsys):
    assert run.main(["sweep", "--preset", "tiny", "--out", str(tmp_path), *argv]) == 2
    err = capsys.readouterr().err
    assert message in err and len(err.strip().splitlines()) == 1
    assert not any(tmp_path.iterdir())
