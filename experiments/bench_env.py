"""Benchmark (not a test): microseconds per action of the MJX Reacher at 1 and 40 vmapped envs.

Prints our setting (RK4, iterations = 1, ls_iterations = 4) beside MuJoCo's default solver and
Euler, each as the median of 5 timed scans of 200 actions, compile excluded; the real
``reacher.step`` runs with each model.
Usage: python experiments/bench_env.py [--envs 1 40]
"""

import argparse

import jax
import mujoco

from sfjax import bench
from sfjax.envs import reacher

SETTINGS = {
    "RK4, iterations=1, ls_iterations=4 (sfjax)": {},
    "RK4, default solver": {"iterations": 100, "ls_iterations": 50},
    "Euler, iterations=1, ls_iterations=4": {"integrator": mujoco.mjtIntegrator.mjINT_EULER},
}


def main():
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--envs", type=int, nargs="+", default=[1, 40])
    args = parser.parse_args()
    print(f"device: {jax.devices()[0].device_kind}; us per action (2 substeps)")
    print(f"{'setting':46s}" + "".join(f"{n:>10d} env" for n in args.envs))
    for name, options in SETTINGS.items():
        model = reacher.make_model(**options)
        print(f"{name:46s}" + "".join(f"{bench.env_step_us(n, model=model, repeats=5)[1]:13.0f} " for n in args.envs))


if __name__ == "__main__":
    main()
