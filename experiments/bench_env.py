"""Benchmark (not a test): microseconds per action of the MJX Reacher at 1 and 40 vmapped envs.

Prints our setting (RK4, iterations = 1, ls_iterations = 4) beside MuJoCo's default solver and
Euler, each as the median of 5 timed scans of 200 actions, compile excluded.
Usage: python experiments/bench_env.py [--envs 1 40]
"""

import argparse
import statistics
import time

import jax
import jax.numpy as jnp
import mujoco
from mujoco import mjx

from sfjax.envs import reacher

SETTINGS = {
    "RK4, iterations=1, ls_iterations=4 (sfjax)": {},
    "RK4, default solver": {"iterations": 100, "ls_iterations": 50},
    "Euler, iterations=1, ls_iterations=4": {"integrator": mujoco.mjtIntegrator.mjINT_EULER},
}


def time_setting(options: dict, n: int, actions: int = 200, repeats: int = 5) -> float:
    model = mujoco.MjModel.from_xml_path(str(reacher.XML_PATH))
    for name, value in options.items():
        setattr(model.opt, name, value)
    mx = mjx.put_model(model)
    data = jax.vmap(lambda q: mjx.make_data(mx).replace(qpos=q))(jax.random.uniform(jax.random.PRNGKey(0), (n, 2)))

    def body(d, a):
        d = d.replace(ctrl=jnp.asarray(reacher.ACTIONS)[a])
        d = jax.lax.fori_loop(0, reacher.SUBSTEPS, lambda _, x: jax.vmap(mjx.step, (None, 0))(mx, x), d)
        return d, None

    acts = jax.random.randint(jax.random.PRNGKey(1), (actions, n), 0, reacher.NUM_ACTIONS)
    run = jax.jit(lambda d: jax.lax.scan(body, d, acts)[0].qpos)
    run(data).block_until_ready()
    times = []
    for _ in range(repeats):
        t0 = time.perf_counter()
        run(data).block_until_ready()
        times.append(time.perf_counter() - t0)
    return statistics.median(times) / actions * 1e6


def main():
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--envs", type=int, nargs="+", default=[1, 40])
    args = parser.parse_args()
    print(f"device: {jax.devices()[0].device_kind}; us per action (2 substeps)")
    print(f"{'setting':46s}" + "".join(f"{n:>10d} env" for n in args.envs))
    for name, options in SETTINGS.items():
        print(f"{name:46s}" + "".join(f"{time_setting(options, n):13.0f} " for n in args.envs))


if __name__ == "__main__":
    main()
