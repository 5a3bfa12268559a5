"""Command line: ``python -m sfjax.run library|transfer|protocol|show|figures ...``; ``--help`` on each lists its flags.

Every input is checked before anything compiles; a bad one ends the run with one line that
names it and exit code 2.
"""

from __future__ import annotations

import argparse
import dataclasses
import logging
import os
import pathlib
import sys
import time

from sfjax import config, inputs, progress, rundir, signals, tasks
from sfjax.envs import reacher

DEFAULT_OUT = pathlib.Path("runs")
# XLA programs compiled once are kept here, so a second run of a command compiles nothing
# (JAX_COMPILATION_CACHE_DIR, where set, wins)
COMPILE_CACHE = pathlib.Path(os.environ.get("XDG_CACHE_HOME") or pathlib.Path.home() / ".cache") / "sfjax" / "xla"


class UsageError(inputs.InputError):
    """A command line that cannot run as given (flags that conflict, a run folder in the way)."""


def _count(name: str):
    """argparse type of an integer flag checked against inputs.RANGES[name]."""
    def parse(text: str) -> int:
        try:
            return inputs.count(name, int(text))
        except ValueError as err:
            raise argparse.ArgumentTypeError(str(err) if isinstance(err, inputs.InputError) else f"{text!r} is not an integer")

    return parse


def _positive(flag: str):
    def parse(text: str) -> float:
        try:
            value = float(text)
        except ValueError:
            raise argparse.ArgumentTypeError(f"{text!r} is not a number")
        if not (value > 0 and value < float("inf")):
            raise argparse.ArgumentTypeError(f"{flag} must be a positive finite number, got {text}")
        return value

    return parse


def _range(name: str) -> str:
    return "[{}, {}]".format(*inputs.RANGES[name])


def _pair(kind: str):
    def parse(text: str) -> tuple[float, float]:
        parts = text.split(",")
        try:
            values = [float(p) for p in parts]
        except ValueError:
            raise argparse.ArgumentTypeError(f"{kind} {text!r} is not two numbers like 0.1,-0.05")
        if len(values) != 2:
            raise argparse.ArgumentTypeError(f"{kind} {text!r} needs exactly 2 comma-separated numbers")
        return values[0], values[1]

    return parse


def add_any_code(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--resume-any-code", action="store_true",
                        help="with --resume, continue checkpoints written by other code (the result then equals an "
                             "uninterrupted run of neither; metrics.json records both)")


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(prog="python -m sfjax.run", description=__doc__.splitlines()[0])
    sub = parser.add_subparsers(dest="command", required=True)

    def common(p, what, rule):
        p.add_argument("--preset", choices=sorted(config.PRESETS), default="quick",
                       help="quick: minutes on a laptop CPU; paper: the paper's protocol (default: quick)")
        p.add_argument("--steps", type=_count("steps"),
                       help=f"environment steps of the {what} phase, {rule} (default: the preset's)")
        p.add_argument("--out", type=pathlib.Path, default=DEFAULT_OUT, help="output folder (default: runs)")
        p.add_argument("--force", action="store_true", help="delete an existing run folder and start again")
        p.add_argument("--resume", action="store_true",
                       help="continue a killed or interrupted run from its last checkpoint (saved every evaluation period)")
        add_any_code(p)
        progress.add_flags(p)
        p.add_argument("--no-video", action="store_true",
                       help="no show.gif of the final greedy policy (default: one, as `show` draws it)")

    lib = sub.add_parser("library", help="train the skill library of each agent and seed")
    lib.add_argument("--agents", default="all",
                     help=f"comma-separated agents from {', '.join(config.AGENTS)}, or all (default: all)")
    lib.add_argument("--seeds", type=_count("seeds"),
                     help=f"number of seeds in {_range('seeds')} (default: the preset's: quick 3, paper 10)")
    lib.add_argument("--d", type=_count("d"), default=32,
                     help=f"feature dimension of learnt features in {_range('d')} (default: 32)")
    lib.add_argument("--first-seed", type=_count("first-seed"), default=0,
                     help="the first seed: seeds N, N+1, ... are those a larger run from 0 gives them (default: 0)")
    lib.add_argument("--set", action="append", default=[], metavar="FIELD=VALUE",
                     help="any other config field, say --set hidden=128 --set batch_size=64 (repeatable; "
                          "recorded with the run's configs in metrics.json)")
    common(lib, "library", f"a multiple of {reacher.EPISODE_LENGTH} (an episode), at most {inputs.RANGES['steps'][1]}")

    tr = sub.add_parser("transfer", help="learn new task vectors on a stored library and act by GPI")
    tr.add_argument("--family", choices=["goal", "speed"], help="a task family of the paper")
    tr.add_argument("--goal", type=_pair("goal"), action="append", default=[], metavar="X,Y",
                    help=f"a goal-reaching task of your own (metres, at a distance from the arm's base in "
                         f"[{tasks.REACH_MIN:.3f}, {reacher.REACH:.3f}], what the arm reaches; repeatable)")
    tr.add_argument("--speed", type=_pair("speed vector"), action="append", default=[], metavar="M1,M2",
                    help="a speed task of your own: reward m1*dtheta1/10 + m2*dtheta2/10 (repeatable)")
    tr.add_argument("--tasks", type=pathlib.Path, metavar="FILE",
                    help='a JSON list of tasks: {"goal": [x, y]}, {"speed": [m1, m2]} or '
                         '{"sum": [[weight, task], ...]}')
    tr.add_argument("--library", type=pathlib.Path,
                    help="library run folder (default: the newest library-* folder under --out)")
    tr.add_argument("--finetune", action="store_true",
                    help="also fine-tune: each agent again with one new skill per task, learnt beside w' "
                         "and started as a library skill, so it starts from the GPI policy (jump-start)")
    tr.add_argument("--w-fit", choices=["adam", "lstsq"], default="adam",
                    help="how w' is fitted: adam on L_r (the paper's), or lstsq: ridge regression of r on phi "
                         "over the agent's transitions, from running sums (default: adam)")
    tr.add_argument("--w-lr", type=_positive("--w-lr"),
                    help="Adam's learning rate of w' (default: the library's, the paper's 5e-4); the fine-tuned "
                         "skills and the learner from scratch keep theirs")
    tr.add_argument("--set", action="append", default=[], metavar="FIELD=VALUE",
                    help="a config field of every transferring agent, say --set batch_size=64 (repeatable; "
                         "not the networks, which the library fixes)")
    common(tr, "transfer", f"a multiple of {inputs.TRANSFER_RANDOM_STEPS} above {inputs.TRANSFER_RANDOM_STEPS} "
                           f"(its random steps come first), at most {inputs.RANGES['steps'][1]}")

    proto = sub.add_parser("protocol", help="the paper's whole protocol in one run: libraries, figures, transfers, REPORT.md")
    proto.add_argument("--preset", choices=["paper", "quick", "tiny"], default="quick",
                       help="paper: 10 seeds, 100K library steps, 10K transfer steps; quick: 3 seeds, 20K and 5K "
                            "(default); tiny: 2 seeds, 1K and 2K, a smoke test whose numbers mean nothing")
    proto.add_argument("--out", type=pathlib.Path, help="output folder (default: runs/protocol-PRESET)")
    proto.add_argument("--force", action="store_true", help="delete an existing protocol folder and start again")
    proto.add_argument("--resume", action="store_true",
                       help="continue a killed run: finished phases are kept, the phase in flight resumes from its last chunk")
    add_any_code(proto)
    progress.add_flags(proto)
    proto.add_argument("--no-compile-ahead", action="store_true",
                       help="on a GPU, do not compile the transfers' programs beside the libraries and figures")
    proto.add_argument("--until", choices=["libraries", "figures", "transfers"],
                       help="stop after this phase (say, the libraries on a GPU); --resume runs the rest, here or elsewhere")

    show = sub.add_parser("show", help="greedy episodes of a stored library's (or transfer's) agents as an animated GIF")
    show.add_argument("--library", type=pathlib.Path,
                      help=f"library run folder (default: the transfer's library, else the newest library-* under {DEFAULT_OUT})")
    show.add_argument("--transfer", type=pathlib.Path, help="a transfer run folder: act on its tasks by GPI with its w'")
    show.add_argument("--agent", action="append", default=[], help="an agent to draw, one row each (repeatable; default: all)")
    show.add_argument("--seed", type=int, default=0, help="the seed shown (default: 0)")
    show.add_argument("--family", choices=["library", "goal", "speed"],
                      help="the tasks drawn: the library's own (default), or a transfer's family")
    show.add_argument("--goal", type=_pair("goal"), action="append", default=[], metavar="X,Y",
                      help="draw only this task of the transfer (repeatable), as --speed and --tasks")
    show.add_argument("--speed", type=_pair("speed vector"), action="append", default=[], metavar="M1,M2",
                      help="draw only this speed task of the transfer (repeatable)")
    show.add_argument("--tasks", type=pathlib.Path, metavar="FILE", help="draw only the tasks of this task file")
    show.add_argument("--out", type=pathlib.Path, metavar="FILE",
                      help="the GIF (default: show-seedN.gif in the transfer's or library's run folder, beside "
                           "the show.gif its own command drew)")

    fig = sub.add_parser("figures", help="Figures 5 and 6 from the d = 8 libraries (with and without auxiliary tasks)")
    fig.add_argument("--library", type=pathlib.Path, help="library run folder (default: OUT/library-d8)")
    fig.add_argument("--seed", type=int, default=0, help="the seed shown (default: 0)")
    fig.add_argument("--out", type=pathlib.Path, default=DEFAULT_OUT,
                     help="the folder whose library-d8 is read without --library (default: runs); the figures "
                          "are written in the library's folder, under figures/")
    return parser


def transfer_tasks(args) -> tasks.TaskSet:
    try:
        custom = [(inputs.task_from_spec({"goal": [x, y]}, "--goal"), f"goal({x:g},{y:g})") for x, y in args.goal]
        custom += [(inputs.task_from_spec({"speed": [m1, m2]}, "--speed"), f"speed({m1:g},{m2:g})")
                   for m1, m2 in args.speed]
        if args.tasks is not None:
            custom += inputs.tasks_from_file(args.tasks)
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


def _run_dir(args, name: str, settings: dict, owned: list[str] | None = None) -> pathlib.Path:
    """args.out/name (args.out itself where name is ""), claimed for this command (sfjax.rundir)."""
    run_dir = args.out / name if name else args.out
    if args.resume_any_code and not args.resume:
        raise UsageError("--resume-any-code goes with --resume")
    try:
        removed = rundir.claim(run_dir, args.command, settings, args.force, args.resume, owned)
    except rundir.RunDirError as err:
        flags = sorted({_flag_of(field, old) for field, old, _ in err.fields})
        raise UsageError(str(err) + (f" ({' '.join(flags)})" if flags else "")) from None
    if removed:
        what = ", ".join(p.name for p in removed) if owned is not None else "its previous run"
        print(f"sfjax: --force removed from {run_dir}: {what}", file=sys.stderr, flush=True)
    return run_dir


# a run.json settings field -> the flag that sets it (sfjax.rundir); config fields without one: --set
FLAGS = {"config.d": "--d", "config.steps": "--steps", "config.eval_every": "--steps", "config.features": "--agents",
         "agents": "--agents", "seeds": "--seeds", "first_seed": "--first-seed", "library": "--library",
         "tasks": "--family/--goal/--speed/--tasks", "steps": "--steps", "finetune": "--finetune", "w_fit": "--w-fit",
         "w_lr": "--w-lr", "preset": "--preset"}


def _flag_of(field: str, old) -> str:
    """The flag (with the run's value) that gives ``field`` the value a run was started with."""
    root = field.split("[")[0]
    if root in FLAGS:
        flag = FLAGS[root]
        return flag if root in ("agents", "tasks", "config.eval_every", "config.features") or old is None else (
            flag if old is True else f"{flag} {old}")
    name = field.split(".", 1)[1] if "." in field else field
    return f"--set {name}={old}"


def full_float32_matmuls() -> None:
    """On a GPU, float32 matrix products in full float32 ("highest"), not TF32, unless the user
    chose (JAX_DEFAULT_MATMUL_PRECISION): TF32 has broken MJX training elsewhere, and it would
    make GPU runs disagree with CPU ones. Recorded in every run's provenance."""
    import jax

    if jax.default_backend() != "cpu" and jax.config.jax_default_matmul_precision is None:
        jax.config.update("jax_default_matmul_precision", "highest")


def _steps(args, default: int, eval_every: int) -> tuple[int, int]:
    return inputs.steps_and_cadence(args.steps or default, eval_every, reacher.EPISODE_LENGTH)


def _final_returns(by_agent: dict) -> str:
    """The last greedy evaluation of each agent, averaged over seeds and tasks."""
    return ", ".join(f"{a} {m['eval_return'][:, -1].mean():.1f}" for a, m in by_agent.items())


def library_command(args) -> None:
    agents = inputs.agent_names(args.agents)
    preset = dict(config.PRESETS[args.preset])
    steps, eval_every = _steps(args, preset.pop("steps", config.Config.steps),
                               preset.pop("eval_every", config.Config.eval_every))
    try:
        cfg = config.Config(**{**preset, "d": args.d, "steps": steps, "eval_every": eval_every,
                               **inputs.config_overrides(args.set)})
    except ValueError as err:
        raise UsageError(str(err))
    seeds = args.seeds or config.PRESET_SEEDS[args.preset]
    from sfjax.library import library_settings

    run_dir = _run_dir(args, f"library-d{args.d}", library_settings(cfg, agents, seeds, args.first_seed))

    full_float32_matmuls()  # imports JAX: after the checks
    from sfjax.library import run_library

    start = time.perf_counter()
    by_agent = run_library(cfg, agents, seeds, run_dir, progress=args.progress, command=args.argv,
                           first_seed=args.first_seed, any_code=args.resume_any_code)
    if not args.no_video:
        _video(by_agent, run_dir, tasks.named_family("library"), run_dir)
    random_ref = next(iter(by_agent.values()))["random_return"].mean()
    print(f"library: {len(agents)} agents x {seeds} seeds x {steps} steps in {time.perf_counter() - start:.0f} s; "
          f"final greedy return {_final_returns(by_agent)}; random agent {random_ref:.1f}; written to {run_dir}")


def _latest_library(out: pathlib.Path) -> pathlib.Path:
    found = sorted(out.glob("library-*"), key=lambda p: p.stat().st_mtime) if out.is_dir() else []
    if not found:
        raise UsageError(f"no skill library under {out}; run `python -m sfjax.run library` first or pass --library")
    return found[-1]


def transfer_command(args) -> None:
    task_set = transfer_tasks(args)
    library_dir = args.library or _latest_library(args.out)
    steps = inputs.transfer_steps(args.steps or config.TRANSFER_STEPS[args.preset])

    from sfjax import checkpoints
    from sfjax.transfer import run_transfer

    full_float32_matmuls()

    overrides = inputs.config_overrides(args.set, inputs.TRANSFER_NOT_SETTABLE)
    library = checkpoints.run_library(library_dir)
    if args.w_fit == "lstsq" and args.w_lr is not None:
        raise UsageError("--w-lr sets Adam's learning rate of w'; --w-fit lstsq fits w' without it: pass one of them")
    try:
        for cfg in library.configs.values():
            dataclasses.replace(cfg, **overrides)  # Config checks the values
    except ValueError as err:
        raise UsageError(str(err))
    fit = ("-lstsq" if args.w_fit == "lstsq" else "") + (f"-wlr{args.w_lr:g}" if args.w_lr is not None else "")
    fit += "".join(f"-{name}{value}" for name, value in sorted(overrides.items()))
    settings = {"library": str(library_dir.absolute()), "tasks": task_set.name, "steps": steps, "finetune": args.finetune,
                "w_fit": args.w_fit, "w_lr": args.w_lr, "overrides": overrides}
    run_dir = _run_dir(args, f"transfer-{task_set.name}-d{library.d}{fit}", settings)
    start = time.perf_counter()
    by_agent = run_transfer(library, task_set, steps, run_dir, progress=args.progress, finetune=args.finetune,
                            command=args.argv, w_fit=args.w_fit, w_lr=args.w_lr, overrides=overrides,
                            any_code=args.resume_any_code)
    if not args.no_video:
        _video(by_agent, run_dir, task_set, library_dir)
    print(f"transfer {task_set.name}: {len(by_agent)} agents x {library.seeds} seeds x {steps} steps in "
          f"{time.perf_counter() - start:.0f} s; final greedy return {_final_returns(by_agent)}; written to {run_dir}")


def protocol_command(args) -> None:
    from sfjax.protocol import OUTPUTS, run_protocol

    args.out = args.out or DEFAULT_OUT / f"protocol-{args.preset}"
    out = _run_dir(args, "", {"preset": args.preset}, owned=OUTPUTS)
    full_float32_matmuls()
    start = time.perf_counter()
    run_protocol(args.preset, out, progress=args.progress, command=args.argv,
                 compile_ahead=not args.no_compile_ahead, until=args.until, any_code=args.resume_any_code)
    done = f"stopped after {args.until} (--resume runs the rest)" if args.until else "done"
    print(f"protocol {args.preset}: {done} in {time.perf_counter() - start:.0f} s; report in {out / 'REPORT.md'}")


def _video(by_agent: dict, run_dir: pathlib.Path, task_set: tasks.TaskSet, library_dir: pathlib.Path) -> None:
    """show.gif of a run just finished, drawn from the episodes its final evaluation traced (seed
    0, as many agents as fit show.MAX_PANELS); a run resumed with nothing left to train traced
    none, and its GIF comes from fresh greedy episodes of the stored agents instead."""
    from sfjax import checkpoints, show
    from sfjax.library import LIBRARY
    from sfjax.transfer import load_transferred

    if show.draw_final(by_agent, task_set.tasks, task_set.names, len(LIBRARY.names), run_dir / "show.gif"):
        return
    library = checkpoints.run_library(library_dir)
    transfer = None if run_dir == library_dir else load_transferred(run_dir)[0]
    stored = transfer or library
    n = tasks.num_tasks(stored.tasks)
    agents = stored.agents[: max(1, show.MAX_PANELS // n)]
    show.show(library, run_dir / "show.gif", agents, 0, transfer, list(range(min(n, show.MAX_PANELS))), task_set.names)


def show_command(args) -> None:
    from sfjax import checkpoints
    from sfjax.show import show
    from sfjax.transfer import load_transferred

    transfer, names, picked = None, None, None
    asked = args.family not in (None, "library") or args.goal or args.speed or args.tasks
    if asked and args.transfer is None:
        raise UsageError("tasks other than the library's need --transfer DIR, the run that learnt their w'")
    wanted = transfer_tasks(args).tasks if asked else None  # checked before anything loads
    if args.transfer is not None:
        transfer, names, library_path = load_transferred(args.transfer)
        library_dir = args.library or library_path.parent
        picked = None if wanted is None else _tasks_of(transfer.tasks, wanted, args.transfer)
    else:
        library_dir = args.library or _latest_library(DEFAULT_OUT)
    library = checkpoints.run_library(library_dir)
    path = args.out or (args.transfer or library_dir) / f"show-seed{args.seed}.gif"
    _check_output_file(path)
    try:
        drawn = show(library, path, args.agent or None, args.seed, transfer, picked, names)
    except ValueError as err:
        raise UsageError(str(err))
    print(f"show: {drawn['panels']} panels x {drawn['frames']} frames written to {path}")


def _check_output_file(path: pathlib.Path) -> None:
    """UsageError, before any work, unless a file can be written at path."""
    if path.is_dir():
        raise UsageError(f"--out {path} is a folder; name the file to write, say {path / 'show.gif'}")
    try:
        path.parent.mkdir(parents=True, exist_ok=True)
        rundir.check_writable(path.parent)
    except (OSError, rundir.RunDirError) as err:
        raise UsageError(f"cannot write {path}: {getattr(err, 'strerror', None) or err}")


def _tasks_of(stored, wanted, where) -> list[int]:
    """Indices in ``stored`` of every task of ``wanted``; UsageError for one it lacks."""
    import jax

    rows = lambda fam: [tasks.digest(jax.tree.map(lambda x: x[i], fam)) for i in range(tasks.num_tasks(fam))]
    have = rows(stored)
    missing = [d for d in rows(wanted) if d not in have]
    if missing:
        raise UsageError(f"the transfer at {where} learnt no w' for {len(missing)} of the tasks asked for")
    return [have.index(d) for d in rows(wanted)]


FIGURES_LIBRARY = ("`python -m sfjax.run library --agents representation,no-aux --d 8 --preset paper` (the paper's: "
                   "10 seeds x 100K steps, over an hour on a 2-core CPU), or for a first look without it "
                   "`python -m sfjax.run library --agents representation,no-aux --d 8` (3 seeds x 20K steps, "
                   "about 6 minutes on a 2-core CPU)")


def figures_command(args) -> None:
    library_dir = args.library or args.out / "library-d8"
    from sfjax import checkpoints

    try:
        library = checkpoints.run_library(library_dir)
    except checkpoints.LibraryError as err:
        raise UsageError(f"{err}; the figures need d = 8 libraries: {FIGURES_LIBRARY}")
    missing = [a for a in ("representation", "no-aux") if a not in library.params]
    if library.d != 8 or missing:
        found = f"has d = {library.d}" if library.d != 8 else f"lacks the agents {', '.join(missing)}"
        raise UsageError(f"the library in {library_dir} {found}; the figures need a d = 8 library with and without "
                         f"auxiliary tasks: {FIGURES_LIBRARY}")
    if not 0 <= args.seed < library.seeds:
        raise UsageError(f"--seed must lie in [0, {library.seeds - 1}] for {library_dir}, got {args.seed}")
    _check_output_file(library_dir / "figures" / "figure5.png")
    from sfjax.figures import make_figures

    data = make_figures(library, library_dir / "figures", seed=args.seed)
    pairs = ", ".join(f"{a}: a{d['most_distant_pair'][0]}/a{d['most_distant_pair'][1]} "
                      f"{d['action_distance'][d['most_distant_pair']]:.3f}" for a, d in data.items())
    print(f"figures written to {library_dir / 'figures'}; largest action-feature distance {pairs}")


def use_compilation_cache() -> None:
    """JAX's persistent compilation cache in COMPILE_CACHE unless the user chose a folder. JAX reads
    JAX_COMPILATION_CACHE_DIR when it is imported, which this module's imports already did, so
    the default goes through its config."""
    import jax

    if jax.config.jax_compilation_cache_dir is None:
        jax.config.update("jax_compilation_cache_dir", str(COMPILE_CACHE))


def main(argv=None) -> int:
    argv = sys.argv[1:] if argv is None else list(argv)
    with signals.handled():
        return _main(argv)


def _main(argv: list[str]) -> int:
    args = build_parser().parse_args(argv)
    args.argv = argv
    use_compilation_cache()
    logging.getLogger("absl").setLevel(logging.CRITICAL)  # orbax logs each failed write's traceback; ours is one line
    if not getattr(sys.unraisablehook, "sfjax", False):  # once a process, though main may run many times
        sys.unraisablehook = _unraisable(sys.unraisablehook)
    from sfjax.checkpoints import CheckpointError, LibraryError
    from sfjax.runner import Interrupted, NumericalError

    try:
        {"library": library_command, "transfer": transfer_command, "protocol": protocol_command,
         "figures": figures_command, "show": show_command}[args.command](args)
    except (inputs.InputError, LibraryError, CheckpointError, rundir.RunDirError) as err:
        print(f"sfjax: error: {err}", file=sys.stderr, flush=True)
        return 2
    except Interrupted as err:
        print(f"sfjax: {err}; continue with --resume", file=sys.stderr)
        return 130
    except NumericalError as err:
        print(f"sfjax: error: {err}", file=sys.stderr)
        return 3
    except Exception as err:
        why = rundir.write_failure(err)
        if why is None:
            raise
        print(f"sfjax: error: a write under {getattr(args, 'out', None) or 'the run folder'} failed: {why}; "
              "free space or pick another --out, then continue with --resume", file=sys.stderr, flush=True)
        return 2
    return 0


def _unraisable(hook):
    """sys.unraisablehook without the closed-event-loop errors of tensorstore writes still in flight
    when a failed orbax save has closed its loop (dozens of tracebacks after the one line that says
    what failed); every other unraisable error as before."""
    def filtered(unraisable):
        if not (isinstance(unraisable.exc_value, RuntimeError) and str(unraisable.exc_value) == "Event loop is closed"):
            hook(unraisable)

    filtered.sfjax = True
    return filtered


if __name__ == "__main__":
    sys.exit(main())
