"""Live curves: the TensorBoard event files a run writes as it trains, read back with
tensorboard's own reader, against what its metrics.json records."""

import sys
import types

import numpy as np
import pytest

from sfjax import run
from sfjax.cli import commands
from sfjax.config import AgentId
from sfjax.loop.phase import ChunkMetrics
from sfjax.storage import live_curves, metrics


def per_period(x: np.ndarray, periods: int) -> np.ndarray:
    """(seeds, episodes, ...) -> (seeds, periods): each evaluation period's episodes averaged."""
    x = np.asarray(x, np.float32)
    return x.reshape(x.shape[0], periods, -1).mean(-1)


@pytest.mark.slow
def test_a_librarys_event_files_hold_its_metrics_curves(library_reference, event_scalars):
    """The shared library run (a child process, the default --log): every evaluation period's
    greedy, training and random returns and losses, averaged over seeds and for each seed."""
    run_dir = library_reference / "library-d32"
    (agent, m), = metrics.read_metrics(run_dir / "metrics.json").items()
    steps, periods = m.eval_steps.tolist(), len(m.eval_steps)
    expected = {
        "return/greedy": np.asarray(m.eval_return, np.float32).mean(-1),
        "return/random_agent": np.asarray(m.random_return, np.float32).mean(-1),
        "return/training": per_period(m.episode_return, periods),
        **{f"loss/{name}": per_period(np.asarray(m.losses)[..., i], periods) for i, name in enumerate(metrics.LOSSES)},
    }
    mean = event_scalars(run_dir / "tensorboard" / agent.name)
    assert set(mean) == set(expected)
    for tag, values in expected.items():
        assert [s for s, _ in mean[tag]] == steps, tag
        np.testing.assert_allclose([v for _, v in mean[tag]], values.mean(0), rtol=1e-5, atol=1e-6, err_msg=tag)
    for seed in range(m.eval_return.shape[0]):
        one = event_scalars(run_dir / "tensorboard" / agent.name / f"seed{seed}")
        for tag, values in expected.items():
            np.testing.assert_allclose([v for _, v in one[tag]], values[seed], rtol=1e-5, atol=1e-6, err_msg=tag)


def chunk(value: float, seeds: int = 2) -> ChunkMetrics:
    """One period of one agent: leading axes (variants 1, seeds)."""
    full = lambda *shape: np.full((1, seeds, *shape), value, np.float32)
    return ChunkMetrics(full(3), np.zeros((1, seeds, 3), int), full(3, 3), full(2, 4))


def test_a_resumed_run_replaces_what_its_killed_run_logged_past_its_checkpoint(tmp_path, event_scalars):
    agent = AgentId("representation")
    with live_curves.LiveCurves("tensorboard", {"": tmp_path}, first_seed=3) as curves:
        for step in (1000, 2000):
            curves.write(step, live_curves.period_values([agent], chunk(step / 1000)))
    with live_curves.LiveCurves("tensorboard", {"": tmp_path}, first_seed=3) as curves:
        curves.resumed_at = 1000  # its checkpoint: step 1000; step 2000 is trained again
        curves.write(2000, live_curves.period_values([agent], chunk(7.0)))
    assert event_scalars(tmp_path / "tensorboard" / "representation")["return/greedy"] == [(1000, 1.0), (2000, 7.0)]
    assert sorted(p.name for p in (tmp_path / "tensorboard" / "representation").glob("seed*")) == ["seed3", "seed4"]


def test_none_writes_nothing_and_wandb_logs_each_agents_tags_offline(tmp_path, monkeypatch):
    agent = AgentId("reward", "gpi")
    with live_curves.LiveCurves("none", {"": tmp_path}) as curves:
        curves.write(1000, live_curves.period_values([agent], chunk(1.0)))
    assert not any(tmp_path.iterdir())
    calls = []

    class Run:
        log = lambda self, values, step: calls.append(("log", step, values))
        finish = lambda self: calls.append(("finish",))

    fake = types.SimpleNamespace(init=lambda **kw: calls.append(("init", kw)) or Run())
    monkeypatch.setitem(sys.modules, "wandb", fake)
    monkeypatch.delenv("WANDB_API_KEY", raising=False)
    monkeypatch.delenv("WANDB_MODE", raising=False)
    with live_curves.LiveCurves("wandb", {"": tmp_path / "transfer-speed-d8"}) as curves:
        curves.write(1000, live_curves.period_values([agent], chunk(2.0)))
    (_, init), *logs, finish = calls
    assert init["mode"] == "offline" and init["name"] == "transfer-speed-d8" and finish == ("finish",)
    assert len(logs) == 3 and all(step == 1000 for _, step, _ in logs)  # the mean over seeds, then each seed
    assert logs[0][2]["reward/return/greedy"] == 2.0 and logs[1][2]["reward/seed0/loss/L_SF"] == 2.0


def test_log_and_drop_state_reach_the_api_from_every_command_that_trains(monkeypatch):
    seen = {}

    class Called(Exception):
        pass

    def capture(name):
        def call(*args, **kwargs):
            seen[name] = kwargs["log"], kwargs["drop_state"]
            raise Called

        return call

    for name in ("train_library", "transfer", "sweep", "protocol"):
        monkeypatch.setattr(commands.api, name, capture(name))
    parser = run.build_parser()
    command = {"library": commands.library_command, "transfer": commands.transfer_command,
               "sweep": commands.sweep_command, "protocol": commands.protocol_command}
    for argv in (["library"], ["transfer", "--family", "goal", "--library", "x"], ["sweep", "--set", "lambda_aux=0,1"],
                 ["protocol"]):
        args = parser.parse_args(argv + ["--log", "none", "--drop-state"])
        args.argv = argv
        with pytest.raises(Called):
            command[argv[0]](args)
    assert seen == dict.fromkeys(("train_library", "transfer", "sweep", "protocol"), ("none", True))
    assert parser.parse_args(["library"]).log == "tensorboard" and not parser.parse_args(["library"]).drop_state
