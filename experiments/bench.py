"""Benchmark (never a test): ``python experiments/bench.py [--seeds 1 10 40] [--envs 1 40 1000]``.

Prints one table and writes it as JSON to results/bench-<device>.json (rewritten after each row,
so a run cut short keeps what it measured):
- env step: microseconds per action (2 substeps) at each vmapped env count;
- library phase: agent-steps/s (seeds x steps / wall, compile excluded) and compile time, with the
  paper's evaluation cadence (a greedy evaluation every 5K steps) inside the timed chunk;
- the gradient step alone (no env, no acting) at each seed count, which splits an iteration's cost;
- a reference loop written the usual way: Python steps native MuJoCo and calls a jitted
  per-step update of the same agent, one seed; and the ratio to the compiled phase;
- bytes per agent of the training state (replay buffer, parameters, optimiser state).
"""

from __future__ import annotations

import argparse
import json
import pathlib
import platform
import time
from typing import Callable, Sequence

import jax
import jax.numpy as jnp
import mujoco
import numpy as np

from sfjax import config, tasks
from sfjax.envs import reacher
from sfjax.learning import buffer as buffer_lib
from sfjax.learning.agent import identity_mask, make_agent
from sfjax.loop import driver
from sfjax.loop import compiled
from sfjax.loop.phase import make_train
from sfjax.storage import metrics

ENV = reacher.ENV
LIB = tasks.family("library", reacher.ENV)
NUM_SKILLS = tasks.num_tasks(LIB)


def env_step_us(n: int, actions: int = 200, step: Callable = reacher.step, reset: Callable = reacher.reset,
                repeats: int = 1) -> tuple[float, float]:
    """(compile s, us per action, the median of ``repeats`` timed runs) of an env ``step`` (default:
    the Reacher's) vmapped over ``n`` envs from ``reset`` in a scan of ``actions`` actions."""
    states = jax.vmap(reset)(jax.random.split(jax.random.PRNGKey(0), n))
    acts = jax.random.randint(jax.random.PRNGKey(1), (actions, n), 0, ENV.num_actions)
    t0 = time.perf_counter()
    run = jax.jit(lambda s: jax.lax.scan(lambda s, a: (jax.vmap(step)(s, a), None), s, acts)[0].obs)
    run = run.lower(states).compile()
    compile_s = time.perf_counter() - t0
    run(states).block_until_ready()
    times = []
    for _ in range(repeats):
        t0 = time.perf_counter()
        run(states).block_until_ready()
        times.append(time.perf_counter() - t0)
    return compile_s, float(np.median(times)) / actions * 1e6


def update_us(seeds: int, reps: int = 500, **fields) -> float:
    """Microseconds per gradient step of the representation agent alone (its Config's ``fields``
    changed, say ``forced=False``), vmapped over seeds, on a full buffer of random transitions."""
    agent = make_agent(config.Config(learning_starts=0, buffer_size=10_000, **fields), ENV, LIB, NUM_SKILLS)
    cfg, weights = agent.cfg, config.loss_weights(agent.cfg)

    def init(key):
        k_params, k_obs = jax.random.split(key)
        params = agent.init_params(k_params)
        obs = jax.random.uniform(k_obs, (cfg.buffer_size, ENV.obs_dim), minval=-1, maxval=1)
        i = jnp.arange(cfg.buffer_size)
        data = buffer_lib.Transition(obs, i % ENV.num_actions, obs[::-1], i % NUM_SKILLS, obs[:, 0])
        buf = buffer_lib.Buffer(data, jnp.int32(0), jnp.int32(cfg.buffer_size))
        return params, agent.optimizer.init(params), buf

    def update(carry, key):
        params, opt_state, buf = carry
        batch = buffer_lib.sample(buf, key, cfg.batch_size)
        params, opt_state, _ = agent.update(params, params, opt_state, batch, weights)
        return (params, opt_state, buf), None

    def run(carry, key):
        step = lambda c, k: jax.vmap(update)(c, jax.random.split(k, seeds))
        return jax.lax.scan(step, carry, jax.random.split(key, reps))[0][0]

    carry = jax.vmap(init)(jax.random.split(jax.random.key(1), seeds))
    compiled = jax.jit(run).lower(carry, jax.random.key(2)).compile()
    jax.block_until_ready(compiled(carry, jax.random.key(3)))
    t0 = time.perf_counter()
    jax.block_until_ready(compiled(carry, jax.random.key(4)))
    return (time.perf_counter() - t0) / reps * 1e6


def chunk_timing(groups: Sequence[compiled.Group], seeds: int) -> tuple[float, float, float, tuple]:
    """(chunk s, lower s, compile s, bytes of each leaf of the initial states) of the groups'
    program: one chunk and its greedy evaluation, timed on its second run; lowering (tracing
    included) and the XLA compile timed apart."""
    phases = tuple(g.phase for g in groups)
    state = compiled.init(tuple(g.phase for g in groups), tuple(driver.train_keys(seeds, len(g.agents)) for g in groups),
                          (None,) * len(groups), tuple(g.families for g in groups), tuple(g.dynamics for g in groups))
    weights = tuple(g.weights for g in groups)
    t0 = time.perf_counter()
    lowered = compiled.chunk_of(phases).lower(phases, state, weights)
    t1 = time.perf_counter()
    program = lowered.compile()
    t2 = time.perf_counter()
    memory = jax.tree.map(lambda x: x.nbytes, state)  # read before the chunk donates the states
    state, m = program(state, weights)
    jax.block_until_ready(m)
    t3 = time.perf_counter()
    state, m = program(state, weights)
    jax.block_until_ready(m)
    return time.perf_counter() - t3, t1 - t0, t2 - t1, memory


def library_rate(seeds: int, steps: int) -> tuple[float, float, dict]:
    """(agent-steps/s, compile s, bytes per agent) of the representation agent's library phase:
    one chunk of ``steps`` steps and its greedy evaluation, timed on its second run."""
    cfg = config.Config(steps=2 * steps, eval_every=steps, learning_starts=0)
    phase = make_train(cfg, ENV, LIB, LIB, "own")
    group = compiled.Group([config.AgentId("representation")], phase, compiled.stack_weights([config.loss_weights(phase.agent.cfg)]))
    chunk_s, lower_s, compile_s, (sizes,) = chunk_timing([group], seeds)
    nbytes = lambda tree: sum(jax.tree.leaves(tree)) // seeds
    memory = {"buffer": nbytes(sizes.buffer), "params": nbytes(sizes.params) * 2,  # with the target copy
              "optimizer": nbytes(sizes.opt_state)}
    return seeds * steps / chunk_s, lower_s + compile_s, memory


def reference_rate(steps: int) -> float:
    """One seed, the usual way: native MuJoCo in Python, a jitted update per step."""
    agent = make_agent(config.Config(learning_starts=0), ENV, LIB, NUM_SKILLS)
    model = reacher.mj_model()
    data = mujoco.MjData(model)
    params = agent.init_params(jax.random.PRNGKey(0))
    opt_state, buf = agent.optimizer.init(params), buffer_lib.init(agent.cfg.buffer_size, ENV.obs_dim)
    weights, mask = config.loss_weights(agent.cfg), identity_mask(NUM_SKILLS)
    act = jax.jit(lambda params, obs, task, key: agent.policy(params, mask, task, agent.cfg.epsilon)(obs, key))

    @jax.jit
    def update(params, target, opt_state, buf, transition, key):
        buf = buffer_lib.add(buf, transition)
        batch = buffer_lib.sample(buf, key, agent.cfg.batch_size)
        return (*agent.update(params, target, opt_state, batch, weights)[:2], buf)

    task_of = jax.jit(lambda o: tasks.rewards(LIB, o, ENV))
    observe = lambda: np.asarray(reacher.observe(jnp.asarray(data.qpos), jnp.asarray(data.qvel)), np.float32)
    key, obs = jax.random.PRNGKey(1), observe()

    def one_step(params, opt_state, buf, obs, key):
        key, k_act, k_up = jax.random.split(key, 3)
        a = int(act(params, obs, 0, k_act))
        data.ctrl[:] = reacher.ACTIONS[a]
        mujoco.mj_step(model, data, reacher.SUBSTEPS)
        nxt = observe()
        tr = buffer_lib.Transition(jnp.asarray(obs), jnp.int32(a), jnp.asarray(nxt), jnp.int32(0),
                                   jnp.float32(task_of(nxt)[0]))
        params, opt_state, buf = update(params, params, opt_state, buf, tr, k_up)
        return params, opt_state, buf, nxt, key

    for _ in range(20):  # compile and warm up
        params, opt_state, buf, obs, key = one_step(params, opt_state, buf, obs, key)
    t0 = time.perf_counter()
    for _ in range(steps):
        params, opt_state, buf, obs, key = one_step(params, opt_state, buf, obs, key)
    jax.block_until_ready(params)
    return steps / (time.perf_counter() - t0)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--seeds", type=int, nargs="+", default=[1, 10, 40])
    parser.add_argument("--envs", type=int, nargs="+", default=[1, 40, 1000])
    parser.add_argument("--steps", type=int, default=5000,
                        help="steps per timed chunk, one evaluation included (a multiple of 100; the paper's cadence is 5000)")
    parser.add_argument("--reference-steps", type=int, default=1000, help="steps of the reference loop")
    parser.add_argument("--out", type=pathlib.Path, default=pathlib.Path("results"))
    args = parser.parse_args()
    device = jax.devices()[0].device_kind
    rows = {"device": device, "machine": platform.node(), "jax": jax.__version__, "commit": metrics.commit()}
    args.out.mkdir(parents=True, exist_ok=True)
    path = args.out / f"bench-{device.replace(' ', '_')}.json"
    save = lambda: path.write_text(json.dumps(rows, indent=1))
    rows["env_step_us"], rows["library"] = {}, {}
    for n in args.envs:
        rows["env_step_us"][n] = env_step_us(n)[1]
        save()
    rows["reference_loop_agent_steps_per_s"] = reference_rate(args.reference_steps)
    save()
    for s in args.seeds:
        rate, compile_s, memory = library_rate(s, args.steps)
        rows["library"][s] = {"agent_steps_per_s": rate, "compile_s": compile_s, "bytes_per_agent": memory,
                              "update_alone_us": update_us(s)}
        save()
    ref = rows["reference_loop_agent_steps_per_s"]
    print(f"device: {device}, commit {rows['commit']}")
    for n, us in rows["env_step_us"].items():
        print(f"env step, {n:5d} envs: {us:10.0f} us per action")
    for s, r in rows["library"].items():
        print(f"library phase, {s:4d} seeds: {r['agent_steps_per_s']:10.0f} agent-steps/s "
              f"({r['agent_steps_per_s'] / ref:6.1f}x the reference loop), compile {r['compile_s']:.0f} s, "
              f"gradient step alone {r['update_alone_us']:.0f} us, "
              f"{sum(r['bytes_per_agent'].values()) / 2**20:.1f} MiB per agent {r['bytes_per_agent']}")
    print(f"reference loop (native MuJoCo + jitted update, 1 seed): {ref:.0f} agent-steps/s")
    print(f"written to {path}")


if __name__ == "__main__":
    main()
