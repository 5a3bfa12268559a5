"""Benchmark (never a test) of what the protocol's programs cost to compile:
``python experiments/compile_bench.py [--preset paper] [--seeds N] [--json PATH]``.

Builds the programs a protocol of the preset compiles, as its phases build them (the libraries'
init and chunk, the transfers' init and chunk, the measurements), and for each one
prints the traced program's equation count (sub-programs included), the optimized HLO's
instruction and fusion counts, and its compile time twice: cold (an empty persistent cache) and
warm (loaded from that cache). Then the parts of one chunk, each compiled alone: the gradient
step, one training step (act, the env step, learn), and the chunk of each group alone, whose
difference from the whole chunk is what lockstep groups add, for each group of both phases.
"""

from __future__ import annotations

import argparse
import json
import pathlib
import tempfile
import time

import jax
import numpy as np

from sfjax import config
from sfjax import tasks as tasks_lib
from sfjax.envs import reacher
from sfjax.learning import buffer as buffer_lib
from sfjax.loop import compiled, driver, rollout
from sfjax.phases import measure, protocol
from sfjax.phases.transfer import program_groups
from sfjax.storage.stored import Library

ENV = reacher.ENV


def equations(jaxpr) -> int:
    """Equations of a jaxpr and of every sub-jaxpr (scan and cond bodies, inner jits)."""
    count = 0
    for eqn in jaxpr.eqns:
        count += 1
        for value in eqn.params.values():
            for sub in value if isinstance(value, (list, tuple)) else [value]:
                inner = getattr(sub, "jaxpr", sub)
                if hasattr(inner, "eqns"):
                    count += equations(inner)
    return count


def cost(name: str, jitted, *args) -> dict:
    """Trace, lower and compile ``jitted`` on ``args`` twice (the second a persistent-cache load)."""
    row = {"program": name, "equations": equations(jitted.trace(*args).jaxpr.jaxpr)}
    for kind in ("cold", "warm"):
        start = time.perf_counter()
        lowered = jitted.lower(*args)
        lowered_at = time.perf_counter()
        text = lowered.compile().as_text()
        row[f"{kind}_lower_s"], row[f"{kind}_compile_s"] = lowered_at - start, time.perf_counter() - lowered_at
    lines = [line for line in text.splitlines() if " = " in line and not line.lstrip().startswith(("HloModule", "//"))]
    row["hlo_instructions"], row["fusions"] = len(lines), sum(" fusion(" in line for line in lines)
    print(f"{name:44s} {row['equations']:7d} {row['hlo_instructions']:9d} {row['fusions']:7d} "
          f"{row['cold_lower_s']:6.2f} {row['cold_compile_s']:8.2f} {row['warm_compile_s']:8.2f}", flush=True)
    return row


def group_name(group: compiled.Group) -> str:
    cfg = group.phase.agent.cfg
    return f"{group.agents[0].role} {cfg.features} d{group.phase.agent.d} x{len(group.agents)}"


def phase_programs(label: str, groups: list[compiled.Group], seeds: int) -> tuple[list[dict], tuple]:
    phases = tuple(g.phase for g in groups)
    args = (phases, tuple(driver.train_keys(seeds, len(g.agents)) for g in groups), tuple(g.params for g in groups),
            tuple(g.families for g in groups), tuple(g.dynamics for g in groups))
    rows = [cost(f"{label} init: {len(groups)} groups", compiled.init, *args)]
    states = compiled.init(*args)
    weights = tuple(g.weights for g in groups)
    rows.append(cost(f"{label} chunk: {len(groups)} groups", compiled.chunk_of(phases), phases, states, weights))
    return rows, states


def untrained_libraries(configs: dict, groups: list[compiled.Group], states: tuple, seeds: int) -> dict[int, Library]:
    """The protocol's libraries with their initial parameters: the transfers' programs depend on
    the libraries' shapes alone."""
    params = {a: jax.tree.map(lambda x: np.asarray(x[v]), s.params) for g, s in zip(groups, states)
              for v, a in enumerate(g.agents)}
    family = tasks_lib.named_family("library", ENV)
    return {d: Library({a.agent: p for a, p in params.items() if a.run == f"d{d}"}, by_agent, seeds, family.name,
                       family.tasks, env=ENV) for d, by_agent in configs.items()}


def parts(groups: list[compiled.Group], states: tuple) -> list[dict]:
    """One chunk's parts, each compiled alone, for each group of a program."""
    rows = []
    for g, state in zip(groups, states):
        phase, weights = g.phase, g.weights

        def update(ts, w, phase=phase):
            batch = buffer_lib.sample(ts.buffer, ts.key, phase.agent.cfg.batch_size)
            return phase.agent.update(ts.params, ts.target_params, ts.opt_state, batch, w)

        def step(ts, w, phase=phase):
            ts, action, key = compiled.over_agents(phase.training.act)(ts)
            nxt, = rollout.step_batched(ENV, [ts.env], [action])
            return compiled.over_agents(phase.training.learn, per_variant=1)(ts, nxt, action, key, w)

        rows.append(cost(f"  gradient step: {group_name(g)}", jax.jit(compiled.over_agents(update, per_variant=1)),
                         state, weights))
        rows.append(cost(f"  training step: {group_name(g)}", jax.jit(step), state, weights))
        rows.append(cost(f"  chunk alone: {group_name(g)}", compiled.chunk_of((phase,)), (phase,), (state,), (weights,)))
    return rows


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--preset", choices=list(config.PRESETS), default="paper")
    parser.add_argument("--seeds", type=int, help="seeds of every program (default: the preset's)")
    parser.add_argument("--json", type=pathlib.Path, help="also write the rows here")
    args = parser.parse_args()
    preset = config.PRESETS[args.preset]
    seeds = args.seeds or preset.seeds
    jax.config.update("jax_compilation_cache_dir", tempfile.mkdtemp(prefix="sfjax-compile-bench-"))
    jax.config.update("jax_persistent_cache_min_compile_time_secs", 0.0)
    print(f"{'program':44s} {'eqns':>7s} {'HLO ops':>9s} {'fusions':>7s} {'lower':>6s} {'compile':>8s} {'warm':>8s}")
    configs, groups = protocol.libraries_program(preset.library, ENV)
    rows, states = phase_programs("libraries", groups, seeds)
    libraries = untrained_libraries(configs, groups, states, seeds)
    specs = [spec for spec, _ in protocol.transfer_specs(preset, libraries)]
    transfer_groups, _, families = program_groups(specs)
    transfer_rows, transfer_states = phase_programs("transfers", transfer_groups, seeds)
    rows += transfer_rows
    errors = measure.error_batches(transfer_groups, [s.params for s in transfer_states])
    skills = measure.skill_batches([(s.run, s.library, f) for s, f in zip(specs, families)])
    kinds = lambda batches: tuple(b.kind for b in batches)
    rows.append(cost("transfers measure", measure.program, kinds(errors), kinds(skills),
                     *measure.program_inputs(errors, skills, 0, seeds)))
    print("parts of the libraries' chunk, each compiled alone:")
    rows += parts(groups, states)
    print("parts of the transfers' chunk, each compiled alone:")
    rows += parts(transfer_groups, transfer_states)
    total = sum(r["cold_compile_s"] + r["cold_lower_s"] for r in rows if not r["program"].startswith(" "))
    print(f"the protocol's programs above: {total:.1f} s to lower and compile cold")
    if args.json:
        args.json.write_text(json.dumps({"preset": args.preset, "seeds": seeds, "device": jax.devices()[0].device_kind,
                                         "jax": jax.__version__, "rows": rows}, indent=1))


if __name__ == "__main__":
    main()
