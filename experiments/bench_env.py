"""Benchmark (not a test): microseconds per action of the MJX Reacher at 1 and 40 vmapped envs.

Prints our setting (RK4, the elbow limit solved in closed form) beside MJX's iterative solver
(one Newton iteration, then MuJoCo's defaults) and Euler, each as the median of 5 timed scans of
200 actions, compile excluded; the real ``reacher.step`` runs with each model and solver.
Usage: python experiments/bench_env.py [--envs 1 40]
"""

import argparse

import jax
import mujoco

from sfjax import bench
from sfjax.envs import reacher

SETTINGS = {  # name: (MuJoCo options, reacher.step's solver)
    "RK4, limit in closed form (sfjax)": ({}, "exact"),
    "RK4, MJX solver, iterations=1, ls_iterations=4": ({}, "mjx"),
    "RK4, MJX solver, MuJoCo's defaults": ({"iterations": 100, "ls_iterations": 50}, "mjx"),
    "Euler, MJX solver, iterations=1": ({"integrator": mujoco.mjtIntegrator.mjINT_EULER}, "mjx"),
}


def main():
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--envs", type=int, nargs="+", default=[1, 40])
    args = parser.parse_args()
    print(f"device: {jax.devices()[0].device_kind}; us per action (2 substeps)")
    print(f"{'setting':46s}" + "".join(f"{n:>10d} env" for n in args.envs))
    for name, (options, solver) in SETTINGS.items():
        model = reacher.make_model(**options)
        print(f"{name:46s}" + "".join(f"{bench.env_step_us(n, model=model, solver=solver, repeats=5)[1]:13.0f} "
                                      for n in args.envs))


if __name__ == "__main__":
    main()
