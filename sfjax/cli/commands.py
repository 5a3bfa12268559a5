"""The command line's commands: each turns its flags into one call of ``sfjax.api`` and prints
what the call returned (``sfjax.run`` dispatches)."""

from __future__ import annotations

import time

import numpy as np

from sfjax import api, config
import sfjax.api.inputs as inputs
from sfjax.api.inputs import UsageError
from sfjax.cli.parser import arm_env, transfer_tasks
from sfjax.storage import layout, metrics, rundir


def _runs(args, env) -> dict:
    """The arguments every command that writes a run passes on as its flags give them (``env``:
    the arm they build, None for the default)."""
    return dict(force=args.force, resume=args.resume, resume_any_code=args.resume_any_code, drop_state=args.drop_state,
                progress=args.progress, log=args.log, command=args.argv, **({} if env is None else {"env": env}))


def state_note(folder) -> str:
    """What a finished run's state/ is, and its size, where the run kept it."""
    size = rundir.state_bytes(folder)
    return f"; its state/ ({size / 2**20:,.0f} MiB) is kept for --resume (--drop-state deletes it)" if size else ""


def summary(by_agent: dict, tasks, episode_length: int) -> str:
    """Each agent's last greedy evaluation averaged over tasks, mean ± 95% CI over seeds, the
    paper's method first; then the random agent's, and the ceiling where the tasks have one (goal
    rewards alone: at most 1 a step)."""
    ordered = sorted(by_agent.items(), key=lambda item: config.paper_first(item[0].name))
    returns = ", ".join("{} {:.1f} ± {:.1f}".format(a.name, *metrics.mean_ci(m.final_return.mean(-1))) for a, m in ordered)
    random_return = np.mean([m.random_return.mean() for m in by_agent.values()])
    goals_alone = not np.any(np.asarray(tasks.speed))
    ceiling = f"; at most {episode_length * float(np.max(np.sum(tasks.goal_weight, -1))):g}" if goals_alone else ""
    return (f"final greedy return (mean ± 95% CI over seeds) {returns}; random agent {random_return:.1f}{ceiling}")


def library_command(args) -> None:
    start = time.perf_counter()
    library = api.train_library(args.agents, d=args.d, seeds=args.seeds, steps=args.steps, first_seed=args.first_seed,
                                preset=args.preset, out=args.out, video=not args.no_video, **_runs(args, arm_env(args)),
                                **inputs.config_overrides(args.set))
    by_agent = library.metrics
    steps = next(iter(by_agent.values())).eval_steps[-1]
    print(f"library: {len(by_agent)} agents x {library.seeds} seeds x {steps} steps in {time.perf_counter() - start:.0f} s; "
          f"{summary(by_agent, library.tasks, library.env.episode_length)}; written to {library.path.parent}"
          f"{state_note(library.path.parent)}")


def transfer_command(args) -> None:
    try:
        library = args.library or api.latest_library(args.out)
    except UsageError:
        transfer_tasks(args, arm_env(args) or api.make_env())  # a task's own error first: it needs no library
        raise
    env = arm_env(args, lambda: api.recorded_env(library))
    task_set = transfer_tasks(args, env or api.recorded_env(library))  # the goals the transfer's arm reaches
    start = time.perf_counter()
    result = api.transfer(library, task_set, steps=args.steps, preset=args.preset,
                          finetune=args.finetune, w_fit=args.w_fit, w_lr=args.w_lr, out=args.out,
                          video=not args.no_video, **_runs(args, env),
                          **inputs.config_overrides(args.set, inputs.TRANSFER_NOT_SETTABLE))
    by_agent, steps = result.metrics, next(iter(result.metrics.values())).eval_steps[-1]
    print(f"transfer {task_set.name}: {len(by_agent)} agents x {result.stored.seeds} seeds x {steps} steps in "
          f"{time.perf_counter() - start:.0f} s; {summary(by_agent, task_set.tasks, result.stored.env.episode_length)}; "
          f"written to {result.path}{state_note(result.path)}")


def sweep_command(args) -> None:
    if (args.then is None) != (args.family is None):
        raise UsageError("--then transfer and --family go together: the family is what the cells transfer to")
    grid, arms, env = inputs.sweep_grid(args.set), inputs.sweep_arms(args.arm)[1], arm_env(args)
    start = time.perf_counter()
    rows = api.sweep(grid, args.agents, seeds=args.seeds, steps=args.steps, transfer=args.family, preset=args.preset,
                     out=args.out, arms=arms, **_runs(args, env))
    cells, agents = len({tuple(r[f] for f in [*grid, *arms]) for r in rows}), len({r["agent"] for r in rows})
    folder = args.out / layout.sweep_name([*grid, *arms], args.family, (env or api.make_env()).name)
    print(f"sweep: {cells} cells x {agents} agents x {len(rows[0]['library_per_seed'])} seeds in "
          f"{time.perf_counter() - start:.0f} s; written to {folder} (sweep.csv: {len(rows)} rows){state_note(folder)}")


def protocol_command(args) -> None:
    start = time.perf_counter()
    out = api.protocol(args.preset, out=args.out, until=args.until, **_runs(args, arm_env(args)))
    done = f"stopped after {args.until} (--resume runs the rest)" if args.until else "done"
    print(f"protocol {args.preset}: {done} in {time.perf_counter() - start:.0f} s; report in {out / 'REPORT.md'}"
          f"{state_note(out) if not args.until else ''}")
