"""The commands that train: library, transfer, sweep, protocol (the command line's; ``sfjax.run`` dispatches).

Each checks its inputs and claims its run folder (``sfjax.storage.rundir``) before anything compiles.
"""

from __future__ import annotations

import pathlib
import sys
import time

from sfjax import config, tasks
from sfjax.api import inputs, task_inputs
from sfjax.cli.parser import DEFAULT_OUT
from sfjax.envs import reacher
from sfjax.storage import rundir


class UsageError(inputs.InputError):
    """A command line that cannot run as given (flags that conflict, a run folder in the way)."""


def transfer_tasks(args) -> tasks.TaskSet:
    try:
        custom = [(task_inputs.task_from_spec({"goal": [x, y]}, reacher.ENV, "--goal"), f"goal({x:g},{y:g})") for x, y in args.goal]
        custom += [(task_inputs.task_from_spec({"speed": [m1, m2]}, reacher.ENV, "--speed"), f"speed({m1:g},{m2:g})")
                   for m1, m2 in args.speed]
        if args.tasks is not None:
            custom += task_inputs.tasks_from_file(args.tasks, reacher.ENV)
    except ValueError as err:
        raise UsageError(str(err))
    if custom and args.family:
        raise UsageError("give either --family or tasks of your own (--goal, --speed, --tasks), not both")
    if custom:  # named after its tasks, so a corrected task file starts a run of its own
        family = tasks.stack([t for t, _ in custom])
        return tasks.TaskSet(f"custom-{tasks.digest(family)}", family, [name for _, name in custom])
    if not args.family:
        raise UsageError("transfer needs --family goal|speed or tasks of your own (--goal, --speed, --tasks)")
    return tasks.named_family(args.family)


def _run_dir(args, name: str, settings: dict, owned: list[str] | None = None, finished: str | None = None) -> pathlib.Path:
    """args.out/name (args.out itself where name is ""), claimed for this command (sfjax.storage.rundir)."""
    run_dir = args.out / name if name else args.out
    if args.resume_any_code and not args.resume:
        raise UsageError("--resume-any-code goes with --resume")
    try:
        removed = rundir.claim(run_dir, args.command, settings, args.force, args.resume, owned, finished)
    except rundir.RunDirError as err:
        if any(field == "library_digest" for field, _, _ in err.fields):
            raise UsageError(f"the library at {settings['library']} is not the one {run_dir} transferred from "
                             "(it was trained again or replaced since): its w' were fitted on the old library's "
                             "skills; --force starts the transfer again on this library") from None
        flags = sorted({_flag_of(field, old) for field, old, _ in err.fields})
        raise UsageError(str(err) + (f" ({' '.join(flags)})" if flags else "")) from None
    if removed:
        what = ", ".join(p.name for p in removed) if owned is not None else "its previous run"
        print(f"sfjax: --force removed from {run_dir}: {what}", file=sys.stderr, flush=True)
    return run_dir


# a run.json settings field -> the flag that sets it (sfjax.storage.rundir); config fields without one: --set
FLAGS = {"config.d": "--d", "config.steps": "--steps", "config.eval_every": "--steps", "config.features": "--agents",
         "agents": "--agents", "seeds": "--seeds", "first_seed": "--first-seed", "library": "--library",
         "tasks": "--family/--goal/--speed/--tasks", "steps": "--steps", "finetune": "--finetune", "w_fit": "--w-fit",
         "w_lr": "--w-lr", "preset": "--preset"}


def _flag_of(field: str, old) -> str:
    """The flag (with the run's value) that gives ``field`` the value a run was started with."""
    root = field.split("[")[0]
    if root not in FLAGS:
        return f"--set {field.split('.', 1)[-1]}={old}"
    flag = FLAGS[root]
    if isinstance(old, bool):  # a switch
        return flag if old else f"no {flag}"
    valueless = old is None or root in ("agents", "tasks", "config.eval_every", "config.features")  # lists, derived
    return flag if valueless else f"{flag} {old}"


def _final_returns(by_agent: dict) -> str:
    """The last greedy evaluation of each agent, averaged over seeds and tasks."""
    return ", ".join(f"{a.name} {m.final_return.mean():.1f}" for a, m in by_agent.items())


def library_command(args) -> None:
    agents = inputs.agent_names(args.agents)
    cfg = inputs.library_config(args.preset, args.d, args.steps, inputs.config_overrides(args.set), reacher.ENV.episode_length)
    steps = cfg.steps
    seeds = args.seeds or config.PRESETS[args.preset].seeds
    from sfjax.phases.library import library_settings, run_library

    run_dir = _run_dir(args, rundir.run_name(args.d), library_settings(cfg, agents, seeds, args.first_seed),
                       finished="library")
    start = time.perf_counter()
    trained = run_library(cfg, agents, seeds, run_dir, reacher.ENV, progress=args.progress, command=args.argv,
                          first_seed=args.first_seed, any_code=args.resume_any_code)
    if not args.no_video:
        _video(trained.traces, run_dir, tasks.named_family("library"), run_dir)
    by_agent = trained.metrics
    random_ref = next(iter(by_agent.values())).random_return.mean()
    print(f"library: {len(agents)} agents x {seeds} seeds x {steps} steps in {time.perf_counter() - start:.0f} s; "
          f"final greedy return {_final_returns(by_agent)}; random agent {random_ref:.1f}; written to {run_dir}")


def latest_library(out: pathlib.Path) -> pathlib.Path:
    found = sorted(out.glob("library-*"), key=lambda p: p.stat().st_mtime) if out.is_dir() else []
    if not found:
        raise UsageError(f"no skill library under {out}; run `python -m sfjax.run library` first or pass --library")
    return found[-1]


def transfer_command(args) -> None:
    task_set = transfer_tasks(args)
    library_dir = args.library or latest_library(args.out)
    steps = inputs.transfer_steps(args.steps or config.PRESETS[args.preset].transfer_steps)

    from sfjax.phases.transfer import run_transfer
    from sfjax.storage import stored

    overrides = inputs.config_overrides(args.set, inputs.TRANSFER_NOT_SETTABLE)
    library = stored.run_library(library_dir, reacher.ENV)
    if args.w_fit == "lstsq" and args.w_lr is not None:
        raise UsageError("--w-lr sets Adam's learning rate of w'; --w-fit lstsq fits w' without it: pass one of them")
    w_fit = args.w_fit or ("adam" if args.w_lr is not None else config.TRANSFER_W_FIT)
    inputs.transfer_overrides(library.configs.values(), overrides)
    settings = {"library": str(library_dir.absolute()), "library_digest": library.digest, "tasks": task_set.name,
                "steps": steps, "finetune": args.finetune, "w_fit": w_fit, "w_lr": args.w_lr, "overrides": overrides}
    named_fit = None if w_fit == config.TRANSFER_W_FIT else w_fit  # folders name a fit other than the default
    run_dir = _run_dir(args, rundir.run_name(library.d, task_set.name, args.finetune, named_fit, args.w_lr, overrides),
                       settings, finished="params")
    start = time.perf_counter()
    trained = run_transfer(library, task_set, steps, run_dir, progress=args.progress, finetune=args.finetune,
                           command=args.argv, w_fit=w_fit, w_lr=args.w_lr, overrides=overrides,
                           any_code=args.resume_any_code)
    if not args.no_video:
        _video(trained.traces, run_dir, task_set, library_dir)
    by_agent = trained.metrics
    print(f"transfer {task_set.name}: {len(by_agent)} agents x {library.seeds} seeds x {steps} steps in "
          f"{time.perf_counter() - start:.0f} s; final greedy return {_final_returns(by_agent)}; written to {run_dir}")


def sweep_command(args) -> None:
    from sfjax.phases import sweep

    agents = inputs.agent_names(args.agents)
    grid = inputs.sweep_grid(args.set)
    if (args.then is None) != (args.family is None):
        raise UsageError("--then transfer and --family go together: the family is what the cells transfer to")
    base, seeds, family, settings = sweep.plan(args.preset, agents, grid, args.steps, args.seeds, args.family,
                                               reacher.ENV.episode_length)
    run_dir = _run_dir(args, rundir.sweep_name(list(grid), args.family), settings)
    start = time.perf_counter()
    rows = sweep.run_sweep(base, agents, grid, seeds, run_dir, reacher.ENV, family,
                           config.PRESETS[args.preset].transfer_steps, progress=args.progress, command=args.argv,
                           any_code=args.resume_any_code)
    n = len(sweep.cells(grid))
    print(f"sweep: {n} cells x {len(agents)} agents x {seeds} seeds in {time.perf_counter() - start:.0f} s; "
          f"written to {run_dir} (sweep.csv: {len(rows)} rows)")


def protocol_command(args) -> None:
    from sfjax.phases.protocol import OUTPUTS, run_protocol

    args.out = args.out or DEFAULT_OUT / f"protocol-{args.preset}"
    out = _run_dir(args, "", {"preset": args.preset}, owned=OUTPUTS)
    start = time.perf_counter()
    run_protocol(args.preset, out, reacher.ENV, progress=args.progress, command=args.argv, until=args.until,
                 any_code=args.resume_any_code)
    done = f"stopped after {args.until} (--resume runs the rest)" if args.until else "done"
    print(f"protocol {args.preset}: {done} in {time.perf_counter() - start:.0f} s; report in {out / 'REPORT.md'}")


def _video(traces: dict, run_dir: pathlib.Path, task_set: tasks.TaskSet, library_dir: pathlib.Path) -> None:
    """show.gif of a run just finished, drawn from the episodes its final evaluation traced (seed
    0, as many agents as fit show.MAX_PANELS); a run resumed with nothing left to train traced
    none, and its GIF comes from fresh greedy episodes of the stored agents instead."""
    from sfjax.phases.library import LIBRARY
    from sfjax.phases.transfer import load_transferred
    from sfjax.storage import stored
    from sfjax.views import show

    if show.draw_final(traces, task_set.tasks, task_set.names, len(LIBRARY.names), run_dir / "show.gif", reacher.ENV):
        return
    drawn = (stored.run_library(library_dir, reacher.ENV) if run_dir == library_dir
             else load_transferred(run_dir, reacher.ENV, library_dir))
    n = tasks.num_tasks(drawn.tasks)
    agents = drawn.agents[: max(1, show.MAX_PANELS // n)]
    show.show(drawn, run_dir / "show.gif", agents, 0, list(range(min(n, show.MAX_PANELS))), task_set.names)
