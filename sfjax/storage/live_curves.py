"""Live curves while a run trains: TensorBoard event files in its run folder (``log="tensorboard"``,
the default), a W&B run (``"wandb"``, offline unless W&B is logged in), or nothing (``"none"``).

TensorBoard: each agent of a run folder writes under ``RUN/tensorboard/<agent>/`` its curves
averaged over seeds, and under ``RUN/tensorboard/<agent>/seed<S>/`` each seed's (the agent's
display name, spaces as underscores: ``representation_fine-tuned``), so that
``tensorboard --logdir runs`` lists every run's agents and overlays them tag by tag. Tags (the
step is the environment step):
- ``return/greedy``, ``return/training`` (epsilon-greedy episodes), ``return/random_agent``: each
  evaluation period's, averaged over tasks;
- ``loss/L_r``, ``loss/L_aux``, ``loss/L_SF``: averaged over the period's episodes;
- ``reward_prediction_nmse/held_out`` and ``/on_policy`` (metrics.json's two NMSEs, averaged over
  tasks): once a transfer is measured, at its last step.
W&B: one run per run folder, the same tags under ``<agent>/`` and ``<agent>/seed<S>/``.
"""

from __future__ import annotations

import os
import pathlib
import time

import numpy as np

from sfjax.storage import layout, metrics

LOGS = ("tensorboard", "wandb", "none")


def check_log(log: str) -> str:
    if log not in LOGS:
        raise ValueError(f"log must be one of {', '.join(LOGS)}, got {log!r}")
    return log


def period_values(agents: list, chunk) -> dict:
    """{(agent, seed or None): {tag: value}} of one evaluation period of a group: ``chunk`` is its
    ChunkMetrics on the host, leading axes (variants, seeds)."""
    per_seed = {
        "return/greedy": np.asarray(chunk.eval_return)[:, :, 0].mean(-1),
        "return/random_agent": np.asarray(chunk.eval_return)[:, :, 1].mean(-1),
        "return/training": np.asarray(chunk.episode_return).mean(-1),
        **{f"loss/{name}": np.asarray(chunk.losses)[..., i].mean(-1) for i, name in enumerate(metrics.LOSSES)},
    }
    return _with_means(agents, per_seed)


def measured_values(by_agent: dict) -> dict:
    """The same for a transfer's measurements ({AgentId: Measured}), for the agents measured."""
    out = {}
    for agent, m in by_agent.items():
        tags = {f"reward_prediction_nmse/{where}": np.asarray(x).mean(-1)[None]
                for where, x in (("held_out", m.reward_prediction_nmse), ("on_policy", m.reward_prediction_nmse_on_policy))
                if x is not None}
        if tags:
            out.update(_with_means([agent], tags))
    return out


def _with_means(agents: list, per_seed: dict) -> dict:
    out = {}
    for v, agent in enumerate(agents):
        seeds = next(iter(per_seed.values())).shape[1]
        out[(agent, None)] = {tag: float(values[v].mean()) for tag, values in per_seed.items()}
        for s in range(seeds):
            out[(agent, s)] = {tag: float(values[v, s]) for tag, values in per_seed.items()}
    return out


class LiveCurves:
    """The curves of one program's agents, each written in the run folder of its run
    (``folders``: AgentId.run -> folder); seed s is labelled first_seed + s. ``resumed_at``: the
    step of the checkpoint a resumed run restarts from; what an earlier run logged after it is
    dropped (TensorBoard's purge), since the resumed run trains and logs those steps again."""

    def __init__(self, log: str, folders: dict[str, pathlib.Path], first_seed: int = 0):
        self.log, self.folders, self.first_seed = check_log(log), dict(folders), first_seed
        self.writers: dict = {}
        self.resumed_at: int | None = None

    def _writer(self, agent, seed):
        key = (agent.run, agent.name, seed) if self.log == "tensorboard" else agent.run
        if key not in self.writers:
            self.writers[key] = self._open(agent, seed)
        return self.writers[key]

    def _open(self, agent, seed):
        run = layout.Run(self.folders[agent.run])
        if self.log == "tensorboard":
            from tensorboardX import SummaryWriter

            where = run.tensorboard / agent.name.replace(" ", "_") / ("" if seed is None else f"seed{self.first_seed + seed}")
            after = None if self.resumed_at is None else self.resumed_at + 1  # events past the checkpoint go
            # the writer's default name, by the second, is one a resume may reuse; in the time order
            # that TensorBoard reads the files in
            return SummaryWriter(str(where), purge_step=after, flush_secs=10, filename_suffix=f".{time.time_ns()}")
        try:
            import wandb
        except ImportError:
            raise ValueError("--log wandb needs W&B: pip install wandb") from None
        mode = os.environ.get("WANDB_MODE") or ("online" if os.environ.get("WANDB_API_KEY") else "offline")
        return wandb.init(project="sfjax", name=run.path.name, dir=str(run.path), mode=mode, reinit="create_new")

    def write(self, step: int, values: dict) -> None:
        """``values`` of ``period_values`` or ``measured_values`` at environment step ``step``."""
        if self.log == "none":
            return
        for (agent, seed), tags in values.items():
            writer = self._writer(agent, seed)
            if self.log == "tensorboard":
                for tag, value in tags.items():
                    writer.add_scalar(tag, value, step)
                writer.flush()  # on disk at once: a period can take minutes
            else:
                prefix = agent.name + ("" if seed is None else f"/seed{self.first_seed + seed}")
                writer.log({f"{prefix}/{tag}": value for tag, value in tags.items()}, step=step)

    def close(self) -> None:
        for writer in self.writers.values():
            writer.close() if self.log == "tensorboard" else writer.finish()
        self.writers.clear()

    def __enter__(self) -> LiveCurves:
        return self

    def __exit__(self, *exc) -> None:
        self.close()
