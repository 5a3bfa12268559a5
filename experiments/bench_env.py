"""Benchmark (not a test): the Reacher's step, us per action and compile s, at each vmapped env count.

Prints sfjax's closed-form arm beside MJX's general step (``reacher.mjx_step``, the model's solver
settings: one Newton iteration, four line searches), and, with ``--against COMMIT``, beside the env step of that
commit of sfjax, loaded from git into the same process. Each cell is the compile of a scan of 200
actions and the median of 5 timed runs of it.
Usage: python experiments/bench_env.py [--envs 1 10 40 1000] [--against 6b8afb7] [--no-mjx]
"""

import argparse
import importlib.util
import pathlib
import subprocess
import sys
import tempfile

import jax

import bench  # experiments/bench.py, beside this script
from sfjax.envs import reacher


def env_of_commit(commit: str):
    """The ``sfjax.envs.reacher`` module (and its reacher.xml) of ``commit``, as a fresh module."""
    folder = pathlib.Path(tempfile.mkdtemp())
    root = pathlib.Path(__file__).resolve().parents[1]
    for name in ("reacher.py", "reacher.xml"):
        source = subprocess.run(["git", "show", f"{commit}:sfjax/envs/{name}"], cwd=root, check=True,
                                capture_output=True).stdout
        (folder / name).write_bytes(source)
    spec = importlib.util.spec_from_file_location(f"reacher_{commit}", folder / "reacher.py")
    module = importlib.util.module_from_spec(spec)
    sys.modules[spec.name] = module
    spec.loader.exec_module(module)
    return module


def main():
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--envs", type=int, nargs="+", default=[1, 10, 40, 1000])
    parser.add_argument("--against", metavar="COMMIT", help="also time the env step of this commit")
    parser.add_argument("--no-mjx", action="store_true", help="leave out MJX's general step")
    args = parser.parse_args()
    settings = {"closed-form arm (sfjax)": (reacher.step, reacher.reset)}
    if args.against:
        old = env_of_commit(args.against)
        settings[f"env step of {args.against}"] = (old.step, old.reset)
    if not args.no_mjx:
        settings["mjx.step, iterations=1, ls_iterations=4"] = (reacher.mjx_step, reacher.reset)
    print(f"device: {jax.devices()[0].device_kind}; us per action (2 substeps) / compile s", flush=True)
    print(f"{'step':44s}" + "".join(f"{n:>12d} env" for n in args.envs), flush=True)
    for name, (step, reset) in settings.items():
        cells = [bench.env_step_us(n, step=step, reset=reset, repeats=5) for n in args.envs]
        print(f"{name:44s}" + "".join(f"{us:9.1f} /{c:5.1f}" for c, us in cells), flush=True)


if __name__ == "__main__":
    main()
