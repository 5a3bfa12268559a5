"""Every user value through one schema (sfjax.api.inputs): property-based tests of the task parser and
the flag checks, and the command line's answer to the inputs that once got through."""

import json
import math
import re

import jax
import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from sfjax import run, tasks
from sfjax.api import inputs, task_inputs
from sfjax.cli import commands
from sfjax.envs import reacher

ENV = reacher.ENV
# derandomized and without deadlines: busy cores and JAX's first calls cannot flake them
PROPERTY = settings(deadline=None, derandomize=True, max_examples=150, suppress_health_check=[HealthCheck.too_slow])
OBS = np.random.default_rng(0).uniform(-3, 3, (16, 4)).astype(np.float32)

any_json = st.recursive(
    st.none() | st.booleans() | st.integers() | st.floats() | st.text(max_size=4),
    lambda inner: st.lists(inner, max_size=3)
    | st.dictionaries(st.sampled_from(["goal", "speed", "sum"]) | st.text(max_size=3), inner, max_size=2),
    max_leaves=12)
odd_numbers = st.floats() | st.integers(-10**400, 10**400) | st.sampled_from([1e308, -1e308, 1e30, "0.1", True, None])
near_numbers = st.floats(-0.25, 0.25) | st.integers(-3, 3) | odd_numbers
near_specs = st.recursive(
    st.builds(lambda k, v: {k: v}, st.sampled_from(["goal", "speed"]), st.lists(near_numbers, min_size=1, max_size=3)),
    lambda inner: st.builds(lambda terms: {"sum": terms}, st.lists(st.tuples(near_numbers, inner).map(list), max_size=3)),
    max_leaves=6)


def goal_in_reach(radius, angle):
    return {"goal": [radius * math.cos(angle), radius * math.sin(angle)]}


valid_specs = st.recursive(
    st.builds(goal_in_reach, st.floats(0.03, 0.2), st.floats(-math.pi, math.pi))
    | st.builds(lambda m: {"speed": m}, st.lists(st.floats(-5, 5), min_size=2, max_size=2)),
    lambda inner: st.builds(lambda terms: {"sum": terms},
                            st.lists(st.tuples(st.floats(-3, 3), inner).map(list), min_size=1, max_size=3)),
    max_leaves=5)


def parse_or_error(text: str) -> list:
    """The property every input must have: valid tasks, or InputError in one line, nothing else."""
    try:
        parsed = task_inputs.tasks_from_text(text, "t.json", ENV)
    except inputs.InputError as err:
        assert str(err) and "\n" not in str(err)
        return []
    for task, _ in parsed:
        coefficients = np.concatenate([np.asarray(task.goal_weight), np.asarray(task.speed)])
        assert np.all(np.abs(coefficients) <= task_inputs.MAX_COEFFICIENT)
        rewards = jax.vmap(lambda o: tasks.reward(task, o, ENV))(OBS)
        assert np.all(np.isfinite(np.asarray(rewards)))
    return parsed


@PROPERTY
@given(any_json)
def test_any_json_value_is_a_valid_task_list_or_one_line_error(value):
    parse_or_error(json.dumps(value))


@PROPERTY
@given(st.lists(near_specs, min_size=1, max_size=3))
def test_near_valid_task_files_are_valid_tasks_or_one_line_errors(specs):
    parse_or_error(json.dumps(specs))


def reward_by_hand(spec, obs):
    (kind, value), = spec.items()
    if kind == "goal":
        return 1 - np.linalg.norm(np.asarray(value) - np.asarray(reacher.fingertip_from_obs(obs)))
    if kind == "speed":
        return float(np.dot(value, obs[2:4]))
    return sum(w * reward_by_hand(t, obs) for w, t in value)


@PROPERTY
@given(valid_specs)
def test_valid_specs_parse_to_their_reward(spec):
    (task, name), = parse_or_error(json.dumps([spec]))
    assert name == "t[0]"
    for obs in OBS[:4]:
        assert float(tasks.reward(task, obs, ENV)) == pytest.approx(reward_by_hand(spec, obs), rel=1e-4, abs=1e-4)


@PROPERTY
@given(st.sampled_from(sorted(inputs.RANGES)), st.integers(-10**9, 10**9) | st.booleans())
def test_counts_lie_in_their_range_or_are_refused(name, value):
    lo, hi = inputs.RANGES[name]
    try:
        assert lo <= inputs.count(name, value) <= hi and not isinstance(value, bool)
    except inputs.InputError as err:
        assert f"--{name}" in str(err)


@PROPERTY
@given(st.lists(st.sampled_from(["representation", "reward", "attached", "no-aux", "dqn", ""]), max_size=5))
def test_agent_lists_are_known_and_unique_or_refused(names):
    try:
        agents = inputs.agent_names(",".join(names))
    except inputs.InputError as err:
        assert "agent" in str(err)
    else:
        assert agents == names and len(set(agents)) == len(agents)


def test_a_file_too_deep_for_the_json_reader_is_named(tmp_path):
    deep = tmp_path / "deep.json"
    deep.write_text("[" + '{"sum": [[1, ' * 3000 + '{"speed": [1, 0]}' + "]]}" * 3000 + "]")
    with pytest.raises(inputs.InputError, match="deep.json nests too deep"):
        task_inputs.tasks_from_file(deep, ENV)


@pytest.mark.parametrize("content, message", [
    ([{"speed": [1e308, 1e308]}], r"task 0 of .*task.speed\[0\] does not fit a float32"),
    ([{"sum": [[1e3, {"speed": [2, 0]}]]}], "task 0 of .*effective coefficients.*within \\+-1000"),
    ([{"goal": [0.1, 0.05]}, {"goal": ["0.1", "0.1"]}], r"task 1 of .*task.goal\[0\] must be a number"),
    ([{"speed": [True, False]}], r"task.speed\[0\] must be a number"),
    ("deep", "nests too deep"),
])
def test_cli_refuses_bad_task_files_before_compiling(tmp_path, capsys, content, message):
    path = tmp_path / "tasks.json"
    text = json.dumps(content) if content != "deep" else "[" + '{"sum": [[1, ' * 3000 + "]]}" * 3000 + "]"
    path.write_text(text)
    assert run.main(["transfer", "--tasks", str(path), "--out", str(tmp_path)]) == 2
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1 and "tasks.json" in err
    assert re.search(message, err), err


@pytest.mark.parametrize("text, message", [
    ('[{"goal": [0.1, 0.05]},]', r"line 1, column 24: a trailing comma before '\]' \(JSON allows none\): \[\{\"goal"),
    ('[\n {"speed": [1, 0],}\n]', r"line 2, column 19: a trailing comma before '\}'.*: \{\"speed\": \[1, 0\],\}"),
    ('[{"goal": [0.1 0.05]}]', r"line 1, column 16: Expecting ',' delimiter"),
])
def test_task_file_syntax_errors_say_where_and_what(tmp_path, text, message):
    path = tmp_path / "tasks.json"
    path.write_text(text)
    with pytest.raises(inputs.InputError, match=message) as err:
        task_inputs.tasks_from_file(path, ENV)
    assert "\n" not in str(err.value)


def test_cli_refuses_an_agent_named_twice(tmp_path, capsys):
    assert run.main(["library", "--agents", "representation,representation", "--out", str(tmp_path)]) == 2
    assert "named more than once" in capsys.readouterr().err
    assert not (tmp_path / "library-d32").exists()


def test_custom_runs_are_named_after_their_tasks(tmp_path):
    names = []
    for i, spec in enumerate([{"speed": [1, 0]}, {"speed": [1, 0]}, {"speed": [0, 1]}]):
        path = tmp_path / f"f{i}.json"
        path.write_text(json.dumps([spec]))
        names.append(commands.transfer_tasks(run.build_parser().parse_args(["transfer", "--tasks", str(path)])).name)
    assert names[0] == names[1] != names[2] and names[0].startswith("custom-")


def test_set_reaches_the_config_and_changes_the_parameter_shapes():
    from sfjax import config, tasks
    from sfjax.envs import reacher
    from sfjax.learning.agent import make_agent

    overrides = inputs.config_overrides(["hidden=128", "batch_size=64", "learning_rate=1e-3"])
    assert overrides == {"hidden": 128, "batch_size": 64, "learning_rate": 1e-3}
    assert inputs.config_overrides(["forced=False"]) == {"forced": False}  # the unforced ablation
    lib = tasks.named_family("library", reacher.ENV).tasks
    shapes = lambda cfg: jax.tree.map(lambda x: x.shape, jax.eval_shape(make_agent(cfg, reacher.ENV, lib, 5).init_params,
                                                                         jax.random.key(0)))
    wide, narrow = shapes(config.Config(**overrides)), shapes(config.Config())
    assert wide["phi"]["params"]["MLP_0"]["Dense_0"]["kernel"] == (reacher.OBS_DIM, 128)
    assert narrow["phi"]["params"]["MLP_0"]["Dense_0"]["kernel"] == (reacher.OBS_DIM, 64)


@pytest.mark.parametrize("flag, message", [
    ("hiden=128", "no such config field"), ("hidden=wide", "int expected"), ("hidden", "NAME=VALUE"),
    ("d=8", "--d"), ("features=reward", "--agents"), ("gamma=1.5", "invalid config value for gamma"),
    ("hidden=0", "invalid config value for hidden"), ("learning_rate=nan", "finite"),
    ("forced=yes", "true or false expected"),
])
def test_bad_set_exits_2_with_one_line(flag, message, capsys, tmp_path):
    assert run.main(["library", "--set", flag, "--out", str(tmp_path)]) == 2
    err = capsys.readouterr().err
    assert message in err and err.count("\n") == 1


@pytest.mark.parametrize("fields, message", [
    ({"hidden": 128}, "set it with the library"), ({"w_fit": "lstsq"}, "--w-fit"), ({"batch_size": 0}, "batch_size"),
    ({"batch": 64}, "no such config field"),
])
def test_transfer_overrides_refuse_what_a_transfer_may_not_set(fields, message):
    """The command line's and the API's one check of a transfer's Config fields."""
    from sfjax import config

    libs = config.agent_configs(config.Config(), ["representation", "reward"]).values()
    with pytest.raises(inputs.InputError, match=message):
        inputs.transfer_overrides(libs, fields)
    assert inputs.transfer_overrides(libs, {"batch_size": 64}) == {"batch_size": 64}


def test_first_seed_gives_the_seeds_of_a_larger_run():
    from sfjax.loop import driver

    larger = jax.random.key_data(driver.train_keys(5, 2))
    assert np.array_equal(jax.random.key_data(driver.train_keys(2, 2, first=3)), larger[:, 3:])
    # every other use of a seed too (the measurements, show, the figures), each from its own base key
    from sfjax.loop import seeding
    from sfjax.phases import figures

    purposes = [seeding.TRAIN, seeding.HELD_OUT, seeding.ON_POLICY, seeding.SKILLS, seeding.SHOW, seeding.FIGURES]
    assert len(set(purposes)) == len(purposes)
    for purpose in purposes:
        larger = jax.random.key_data(seeding.seed_keys(purpose, 0, 5))
        assert np.array_equal(jax.random.key_data(seeding.seed_keys(purpose, 3, 2)), larger[3:])
    for alone, within in zip(figures.figure_keys(3, 2), figures.figure_keys(0, 5)):
        assert np.array_equal(jax.random.key_data(alone), jax.random.key_data(within)[3:])
    with pytest.raises(SystemExit) as stop:  # argparse's own exit for a bad flag value
        run.main(["library", "--first-seed", "-1"])
    assert stop.value.code == 2


def test_progress_flags():
    parse = run.build_parser().parse_args
    for command in (["library"], ["transfer", "--family", "speed"], ["protocol"]):
        assert parse(command).progress == "bar"
        assert parse([*command, "--progress", "lines"]).progress == "lines"
        assert parse([*command, "--no-progress"]).progress == "off"
        with pytest.raises(SystemExit):
            parse([*command, "--progress", "verbose"])


def test_commands_keep_compiled_programs_in_a_persistent_cache(tmp_path):
    """Without JAX_COMPILATION_CACHE_DIR a command caches in XDG_CACHE_HOME/sfjax/xla (JAX is
    imported before main runs, so setting the variable there would come too late)."""
    import os
    import subprocess
    import sys

    env = {k: v for k, v in os.environ.items() if not k.startswith("JAX_COMPILATION_CACHE")}
    code = ("from sfjax import run; run.main(['show', '--library', 'nowhere']); import jax; "
            "print(jax.config.jax_compilation_cache_dir)")
    out = subprocess.run([sys.executable, "-c", code], env={**env, "XDG_CACHE_HOME": str(tmp_path)},
                         capture_output=True, text=True, check=True).stdout
    assert out.strip().splitlines()[-1] == str(tmp_path / "sfjax" / "xla")


def help_of(command: str, flag: str) -> str:
    sub = next(a for a in run.build_parser()._actions if a.dest == "command").choices[command]
    return " ".join(next(a for a in sub._actions if flag in a.option_strings).help.split())


def test_the_step_rules_the_help_states_are_the_rules_the_commands_apply():
    """Each --steps help states 'a multiple of N' (and for a transfer 'above N'): the command's rule
    takes multiples of N and refuses what lies between them, so help and rule cannot drift apart."""
    from sfjax.envs import reacher

    rules = {"library": lambda s: inputs.steps_and_cadence(s, 1000, reacher.EPISODE_LENGTH)[0],
             "transfer": inputs.transfer_steps}
    for command, rule in rules.items():
        text = help_of(command, "--steps")
        n = int(re.search(r"a multiple of (\d+)", text).group(1))
        above = re.search(r"above (\d+)", text)
        low = int(above.group(1)) + n if above else n
        assert rule(low) == low and rule(5 * low) == 5 * low, text
        for bad in (low + n // 2, low + 1, *([int(above.group(1))] if above else [])):
            with pytest.raises(inputs.InputError):
                rule(bad)
    parser = run.build_parser()
    assert "show" in parser.format_help() and "show" in run.__doc__.splitlines()[0]
    for command in ("show", "transfer"):
        sub = next(a for a in parser._actions if a.dest == "command").choices[command]
        assert all(a.help for a in sub._actions), [a.dest for a in sub._actions if not a.help]


def test_the_goal_help_gives_the_reachable_range():
    lo, hi = map(float, re.search(r"\[([\d.]+), ([\d.]+)\]", help_of("transfer", "--goal")).groups())
    assert task_inputs.task_from_spec({"goal": [0.0, (lo + hi) / 2]}, ENV) is not None
    for radius in (lo - 0.002, hi + 0.002):
        with pytest.raises(inputs.InputError):
            task_inputs.task_from_spec({"goal": [radius, 0.0]}, ENV)
    assert abs(lo - reacher.REACH_MIN) < 1e-3 and abs(hi - reacher.REACH) < 1e-3
