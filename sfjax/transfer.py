"""Transfer by GPI: new task vectors w' on frozen phi and Psi, against a learner from scratch.

Every agent of a library transfers, all seeds and tasks in one compiled program per feature
kind. The agent gets only the task index and the reward: w' is fitted by L_r on its own
transitions (Adam, the library's learning rate), and it acts by argmax_a max_j Psi_j(s, a)^T w'.
"""

from __future__ import annotations

import dataclasses
import functools
import pathlib

import jax
import jax.numpy as jnp
import numpy as np

from sfjax import checkpoints, config, losses, metrics, networks, plots
from sfjax import tasks as tasks_lib
from sfjax.buffer import Transition
from sfjax.envs import reacher
from sfjax.library import train_agents
from sfjax.train import identity_mask, make_train

SCRATCH = "from scratch"
FINETUNED = plots.FINETUNED  # suffix of a fine-tuned agent's name
HELD_OUT_EPISODES = 10  # random-policy episodes for the off-policy NMSE
ON_POLICY_EPISODES = 4  # greedy episodes per task for the on-policy NMSE


def transfer_config(lib_cfg: config.Config, steps: int, train: str) -> config.Config:
    """The paper's transfer protocol: 1K random steps fill the buffer, then learning."""
    return dataclasses.replace(lib_cfg, train=train, steps=steps, learning_starts=1_000,
                               eval_every=1_000, buffer_size=steps)


def _rollouts(key: jax.Array, episodes: int, choose) -> Transition:
    """``episodes`` episodes from reset, acting by choose(obs, key) -> action: leaves (episodes * T, ...)."""

    def episode(key):
        k_reset, k_steps = jax.random.split(key)

        def body(env, k):
            a = choose(env.obs, k)
            nxt = reacher.step(env, a)
            return nxt, (env.obs, a, nxt.obs)

        _, out = jax.lax.scan(body, reacher.reset(k_reset), jax.random.split(k_steps, reacher.EPISODE_LENGTH))
        return out

    obs, actions, next_obs = jax.vmap(episode)(jax.random.split(key, episodes))
    n = episodes * reacher.EPISODE_LENGTH
    zeros = jnp.zeros(n, jnp.int32)
    return Transition(obs.reshape(n, -1), actions.reshape(n), next_obs.reshape(n, -1), zeros, zeros * 0.0)


@functools.partial(jax.jit, static_argnums=1)
def random_transitions(key: jax.Array, episodes: int) -> Transition:
    """Held-out transitions of a uniformly random policy: leaves of shape (episodes * T, ...)."""
    return _rollouts(key, episodes, lambda obs, k: jax.random.randint(k, (), 0, reacher.NUM_ACTIONS))


def policy_transitions(act, params: dict, key: jax.Array, num_tasks: int, episodes: int) -> Transition:
    """Held-out transitions of the agent's own greedy policy on each task (fresh episodes, not its
    buffer): leaves of shape (num_tasks, episodes * T, ...)."""

    def task_rollouts(task, key):
        return _rollouts(key, episodes, lambda obs, k: act(params, obs, task, k, 0.0))

    return jax.vmap(task_rollouts)(jnp.arange(num_tasks), jax.random.split(key, num_tasks))


def prediction_error(params: dict, cfg: config.Config, library: tasks_lib.Task, family: tasks_lib.Task,
                     batch: Transition) -> jax.Array:
    """Normalised squared error of phi^T w' against each task's reward, per task: (num_tasks,).

    1 means no better than predicting the mean reward; 0 is a perfect fit.
    """
    phi = losses.transition_features(params, cfg, library, batch)
    pred = phi @ params["w"].T  # (n, num_tasks)
    true = jax.vmap(lambda o: tasks_lib.rewards(family, o))(batch.next_obs)
    return jnp.mean((pred - true) ** 2, 0) / jnp.maximum(jnp.var(true, 0), 1e-8)


def reward_prediction_errors(cfg: config.Config, library: tasks_lib.Task, family: tasks_lib.Task,
                             skill_mask: jax.Array, held_out: Transition):
    """Compiled (params, keys) -> (NMSE on ``held_out``, NMSE on fresh greedy episodes of the
    agent's own policy for each task), both (seeds, num_tasks), vmapped over seeds."""
    act = make_train(cfg, library, family, skill_mask).act
    n_tasks = tasks_lib.num_tasks(family)

    def errors(params, key):
        own = policy_transitions(act, params, key, n_tasks, ON_POLICY_EPISODES)
        on_policy = jax.vmap(lambda b: prediction_error(params, cfg, library, family, b))(own)
        return prediction_error(params, cfg, library, family, held_out), jnp.diagonal(on_policy)

    return jax.jit(jax.vmap(errors))


def run_transfer(lib_params: dict, meta: dict, library_dir: pathlib.Path, family_name: str,
                 family: tasks_lib.Task, task_names: list[str], steps: int, run_dir: pathlib.Path,
                 progress: bool = True, finetune: bool = False) -> dict:
    """Transfer every agent of a library loaded by checkpoints.load_library from library_dir.

    With ``finetune``, every agent also runs a second time with one new skill per task that
    learns beside w' (the jump-start of the paper's Section 4.1), as "<agent> fine-tuned".
    """
    lib_cfg = checkpoints.config_from_meta(meta)
    library = checkpoints.task_from_json(meta["tasks"])
    seeds, n_tasks, n_skills = meta["seeds"], tasks_lib.num_tasks(family), tasks_lib.num_tasks(library)

    cfg = transfer_config(lib_cfg, steps, train="w")
    agent_cfgs = {agent: dataclasses.replace(cfg, features=config.AGENTS[agent][0]) for agent in lib_params}
    start = {agent: {**p, "w": np.zeros((seeds, n_tasks, networks.feature_dim(agent_cfgs[agent], n_skills)), np.float32)}
             for agent, p in lib_params.items()}
    gpi_mask = jnp.ones((n_tasks, n_skills), bool)
    params, by_agent = train_agents(cfg, meta["agents"], seeds, library, family, gpi_mask, params=start,
                                    desc=f"transfer {family_name}", progress=progress,
                                    state_dir=run_dir / "state" / "gpi")

    scratch_cfg = transfer_config(dataclasses.replace(lib_cfg, features="learnt"), steps, train="all")
    _, scratch = train_agents(scratch_cfg, ["representation"], seeds, family, family, identity_mask(n_tasks),
                              desc=f"{family_name} from scratch", progress=progress,
                              state_dir=run_dir / "state" / "scratch")
    by_agent[SCRATCH] = scratch["representation"]

    ft_mask = jnp.concatenate([gpi_mask, jnp.eye(n_tasks, dtype=bool)], axis=1)
    if finetune:
        ft_start = {agent: {**p, "psi_new": networks.new_skills_from(
            p["psi"], n_skills, n_tasks, networks.feature_dim(agent_cfgs[agent], n_skills))}
            for agent, p in start.items()}
        ft_params, ft = train_agents(dataclasses.replace(cfg, train="finetune"), meta["agents"], seeds, library,
                                     family, ft_mask, params=ft_start, desc=f"{family_name} fine-tuned",
                                     progress=progress, state_dir=run_dir / "state" / "finetune")
        for agent in meta["agents"]:
            params[agent + FINETUNED], by_agent[agent + FINETUNED] = ft_params[agent], ft[agent]
            agent_cfgs[agent + FINETUNED] = dataclasses.replace(agent_cfgs[agent], train="finetune")

    held_out = random_transitions(jax.random.key(10_000), HELD_OUT_EPISODES)
    keys = jax.random.split(jax.random.key(10_001), seeds)
    error_fns = {}  # agents of one config (say representation and no-aux) share one compiled function
    for agent, p in params.items():
        c = agent_cfgs[agent]
        if c not in error_fns:
            mask = ft_mask if c.train == "finetune" else gpi_mask
            error_fns[c] = reward_prediction_errors(c, library, family, mask, held_out)
        off, on = error_fns[c](p, keys)
        by_agent[agent]["reward_prediction_nmse"] = np.asarray(off)  # (seeds, num_tasks)
        by_agent[agent]["reward_prediction_nmse_on_policy"] = np.asarray(on)

    run_dir.mkdir(parents=True, exist_ok=True)
    metrics.write_json(run_dir / "metrics.json", {"library": str(library_dir), "tasks": task_names, **by_agent})
    metrics.write_eval_csv(run_dir / "eval.csv", by_agent, task_names)
    write_final_table(run_dir / "final_returns.csv", by_agent, task_names)
    plots.plot_curves(by_agent, f"Transfer to the {family_name} tasks (library d = {lib_cfg.d})",
                      run_dir / f"transfer_{family_name}.png")
    return by_agent


def write_final_table(path: pathlib.Path, by_agent: dict, task_names: list[str]) -> None:
    """Final greedy return per agent and task (mean and 95% CI over seeds), and both NMSEs."""
    rows = ["agent,task,final_return_mean,final_return_ci95,"
            "reward_prediction_nmse_random_mean,reward_prediction_nmse_on_policy_mean"]
    for agent, m in by_agent.items():
        final = np.asarray(m["eval_return"])[:, -1, :]  # (seeds, tasks)
        mean, half = metrics.mean_ci(final, axis=0)
        nmse = [np.asarray(m.get(k, np.full_like(final, np.nan))).mean(0)
                for k in ("reward_prediction_nmse", "reward_prediction_nmse_on_policy")]
        for t, name in enumerate(task_names):
            rows.append(f"{agent},{name},{mean[t]:.3f},{half[t]:.3f},{nmse[0][t]:.4f},{nmse[1][t]:.4f}")
        rows.append(f"{agent},all,{final.mean(-1).mean():.3f},{metrics.mean_ci(final.mean(-1))[1]:.3f},"
                    f"{nmse[0].mean():.4f},{nmse[1].mean():.4f}")
    path.write_text("\n".join(rows) + "\n")
