"""Where one action of the Reacher goes: the kernels of its compiled step, by MJX stage.

Compiles the env step (--step: the closed-form arm, ``reacher.step``, or MJX's general
``reacher.mjx_step``) vmapped over --envs envs inside a ``lax.scan`` (as training runs it),
reads the optimised HLO, and counts the kernels one action launches: every fusion, custom call
(cuBLAS, cuSolver, ...) and unfused operation that does work, times the trip counts of the loops
around it, each attributed to the MJX stage its metadata's name stack names (kinematics and
inertia, velocity dynamics, actuation, acceleration, constraint solver, integration, other: the
closed form's operations are all "other").
Prints one JSON line; on a GPU each counted op is one kernel launch.
Usage: python experiments/count_kernels.py [--envs 10] [--step closed-form|mjx]
"""

import argparse
import collections
import json
import re

import jax
import jax.numpy as jnp

from sfjax.envs import reacher

ACTIONS = 16  # the scan's length; counts are divided by it
STEPS = {"closed-form": reacher.step, "mjx": reacher.mjx_step}

# MJX's named scopes (in each op's metadata) by the stage of a step they compute
STAGES = {"fwd_position": "kinematics and inertia", "fwd_velocity": "velocity dynamics",
          "fwd_actuation": "actuation", "fwd_acceleration": "acceleration", "solve": "constraint solver"}
FREE = {"parameter", "constant", "get-tuple-element", "tuple", "bitcast", "reshape", "broadcast",
        "slice", "iota", "after-all", "partition-id", "replica-id", "copy-start", "copy-done"}


def stage_of(line: str) -> str:
    name = re.search(r'op_name="([^"]+)"', line)
    name = name.group(1) if name else ""
    found = re.findall(r"forward/(\w+)", name)
    if found and found[-1] in STAGES:
        return STAGES[found[-1]]
    return "integration" if any(k in name for k in ("rungekutta4", "euler")) else "other"


def computations(hlo: str) -> dict[str, list[str]]:
    comps, name = {}, None
    for line in hlo.splitlines():
        head = re.match(r"(?:ENTRY )?%?([\w.\-]+) .*\{$", line)
        if head and not line.startswith(" "):
            name, comps[head.group(1)] = head.group(1), []
        elif name is not None and line.startswith("  ") and "=" in line:
            comps[name].append(line.strip())
    return comps


def count(comps: dict, name: str, kernels: collections.Counter, times: int, unknown: list) -> None:
    """Add the kernels that computation ``name`` launches, run ``times`` times, to ``kernels``:
    a while loop's body and condition count once per trip (its known trip count; 1 where XLA
    knows none, noted in ``unknown``), a call or conditional's computations as inlined."""
    for line in comps[name]:
        op = re.search(r" ([a-z][a-z0-9\-]*)\(%", line)  # the opcode, before its first operand
        if op is None or op.group(1) in FREE:
            continue
        if op.group(1) == "while":
            trips = re.search(r'known_trip_count":\{"n":"(\d+)"', line)
            if trips is None:
                unknown.append(stage_of(line))
            n = int(trips.group(1)) if trips else 1
            count(comps, re.search(r"body=%?([\w.\-]+)", line).group(1), kernels, times * n, unknown)
            count(comps, re.search(r"condition=%?([\w.\-]+)", line).group(1), kernels, times * (n + 1), unknown)
        elif op.group(1) in ("call", "conditional"):
            for callee in re.findall(r"(?:to_apply|branch_computations=\{|true_computation|false_computation)=?%?([\w.\-]+)", line):
                count(comps, callee, kernels, times, unknown)
        else:
            kernels[stage_of(line)] += times


def main():
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--envs", type=int, default=10)
    parser.add_argument("--step", choices=sorted(STEPS), default="closed-form")
    args = parser.parse_args()
    states = jax.vmap(reacher.reset)(jax.random.split(jax.random.key(0), args.envs))
    one_step = STEPS[args.step]

    def run(states):
        step = lambda s, a: (jax.vmap(one_step)(s, a), None)
        return jax.lax.scan(step, states, jnp.zeros((ACTIONS, args.envs), jnp.int32))[0]

    hlo = jax.jit(run).lower(states).compile().as_text()
    comps = computations(hlo)
    entry = re.search(r"ENTRY %?([\w.\-]+)", hlo).group(1)
    kernels, unknown = collections.Counter(), []
    count(comps, entry, kernels, 1, unknown)
    per_action = {stage: n / ACTIONS for stage, n in kernels.most_common()}
    print(json.dumps({"device": jax.devices()[0].device_kind, "envs": args.envs, "step": args.step,
                      "kernels_per_action": sum(per_action.values()), "by_stage": per_action,
                      "loops_of_unknown_trip_count_counted_once": unknown}))


if __name__ == "__main__":
    main()
