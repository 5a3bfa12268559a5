"""The command line's parser: every command, flag and help text; the flags' types check their values."""

from __future__ import annotations

import argparse
import pathlib
import re

from sfjax import config
import sfjax.api.inputs as inputs
import sfjax.api.task_inputs as task_inputs
from sfjax import tasks as tasks_lib
from sfjax.api.inputs import UsageError
from sfjax.envs import arm_models, reacher
from sfjax.loop import progress
from sfjax.storage.live_curves import LOGS

DEFAULT_OUT = pathlib.Path("runs")
DESCRIPTION = ("Successor features and GPI on the Reacher: train skill libraries (library), transfer them (transfer), "
               "the paper's whole protocol (protocol), a grid of configs (sweep), look at stored runs (show, figures). "
               "--help on each command lists its flags.")


def _preset_help() -> str:
    steps = lambda p: f"{config.Config(**p.library).steps // 1000}K"
    return "; ".join(f"{name}: {p.seeds} seeds, {steps(p)} library steps, {p.transfer_steps // 1000}K transfer steps"
                     for name, p in config.PRESETS.items()) + (" (quick: minutes on a laptop CPU, the default; tiny: a "
                                                               "smoke test whose numbers mean nothing)")


PRESET_HELP = _preset_help()
TRANSFER_PRESET_HELP = ("the transfer's steps: " + "; ".join(f"{name}: {p.transfer_steps // 1000}K"
                                                               for name, p in config.PRESETS.items())
                        + " (quick, the default; the library fixes its seeds and networks)")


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


PAIRS = ("--goal", "--speed")  # flags whose value may start with a minus sign
NUMBERS = re.compile(r"^-[\d.]+(,-?[\d.]+)*$")


def with_pairs_joined(argv: list[str]) -> list[str]:
    """``--goal -0.1,0.05`` as ``--goal=-0.1,0.05``: argparse reads a value that starts with a minus
    sign and is not one plain number as a flag of its own, though half the workspace has one."""
    out = []
    for arg in argv:
        if out and out[-1] in PAIRS and NUMBERS.match(arg):
            out[-1] = f"{out[-1]}={arg}"
        else:
            out.append(arg)
    return out


def _version() -> str:
    from importlib import metadata

    try:
        return metadata.version("sfjax")
    except metadata.PackageNotFoundError:  # run from a source tree that was not installed
        return "(not installed)"


def run_flags(parser: argparse.ArgumentParser, force: str, resume: str) -> None:
    """--force, --resume, --resume-any-code and the progress flags of a command that writes a run."""
    parser.add_argument("--force", action="store_true", help=force)
    parser.add_argument("--resume", action="store_true", help=resume)
    parser.add_argument("--drop-state", action="store_true",
                        help="once the run succeeded, delete its state/ (the training state, which only --resume "
                             "reads; the run's summary line gives its size)")
    parser.add_argument("--resume-any-code", action="store_true",
                        help="with --resume, continue checkpoints written by other code (the result then equals an "
                             "uninterrupted run of neither; metrics.json records both)")
    progress.add_flags(parser)
    parser.add_argument("--log", choices=LOGS, default="tensorboard",
                        help="live curves as the run trains: tensorboard (event files in the run folder's tensorboard/, "
                             "the default: `tensorboard --logdir runs`), wandb (W&B; offline unless logged in), or none")


ARM_FIELDS = "; ".join(f"{name}: {what}" for name, (what, _, _) in arm_models.EDITS.items())


def arm_flags(parser: argparse.ArgumentParser, default: str = "the bundled reacher.xml", sweep: bool = False) -> None:
    """--model and --arm: the arm a command's env steps (a sweep's --arm may also list values to sweep)."""
    parser.add_argument("--model", type=pathlib.Path, metavar="FILE.xml",
                        help=f"the arm, an MJCF file of a two-hinge planar arm read in closed form (default: {default})")
    swept = (", or FIELD=V1,V2,...: a field of the grid, every arm in one program (not the lengths or the elbow "
             "limit)") if sweep else ""
    parser.add_argument("--arm", action="append", default=[], metavar="FIELD=VALUE",
                        help=f"an edit of the arm, applied to its model before it is read (repeatable){swept}: {ARM_FIELDS}")
    parser.add_argument("--random-arm", action="append", default=[], metavar="FIELD=V1,V2,...",
                        help="each episode's arm drawn uniformly from every combination of these values (repeatable; "
                             "domain randomisation, over --arm's edits; not the lengths or the elbow limit)")


def arm_env(args, recorded=None):
    """The env of --model, --arm and --random-arm; None where none is given. ``recorded()``: the
    env of the run a command reads, whose arm --arm edits unless --model or --random-arm give
    another. A sweep's --arm FIELD=V1,V2,... is a field of its grid (``inputs.sweep_arms``)."""
    edits = inputs.sweep_arms(args.arm)[0] if args.command == "sweep" else inputs.arm_edits(args.arm)
    if args.model is None and not edits and not args.random_arm:
        return None
    base = recorded() if recorded is not None and args.model is None and not args.random_arm else None
    if base is not None and base.edit is not None:
        try:
            return base.edit(**edits)
        except ValueError as err:
            raise inputs.InputError(str(err)) from None
    return inputs.arm_env(args.model, edits, inputs.random_arm(args.random_arm))


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(prog="python -m sfjax.run", description=DESCRIPTION)
    parser.add_argument("--version", action="version", version=f"sfjax {_version()}")
    sub = parser.add_subparsers(dest="command", required=True)

    def common(p, what, rule, video=True):
        p.add_argument("--preset", choices=list(config.PRESETS), default="quick",
                       help=TRANSFER_PRESET_HELP if what == "transfer" else PRESET_HELP)
        p.add_argument("--steps", type=_count("steps"),
                       help=f"environment steps of the {what} phase, {rule} (default: the preset's; steps at or "
                            "below learning_starts learn nothing, and a warning says so)")
        p.add_argument("--out", type=pathlib.Path, default=DEFAULT_OUT, help="output folder (default: runs)")
        run_flags(p, "delete the command's existing run folder (nothing else) and start again",
                  "continue a killed or interrupted run from its last checkpoint (saved every evaluation period)")
        if video:  # a sweep draws none
            p.add_argument("--no-video", action="store_true",
                           help="no show.gif of the final greedy policy (default: one, as `show` draws it)")

    lib = sub.add_parser("library", help="train the skill library of each agent and seed")
    lib.add_argument("--agents", default="all",
                     help=f"comma-separated agents from {', '.join(config.AGENTS)}, or all (default: all)")
    lib.add_argument("--seeds", type=_count("seeds"),
                     help=f"number of seeds in {_range('seeds')} (default: the preset's)")
    lib.add_argument("--d", type=_count("d"), default=32,
                     help=f"feature dimension of learnt features in {_range('d')} (default: 32)")
    lib.add_argument("--first-seed", type=_count("first-seed"), default=0,
                     help="the first seed: seeds N, N+1, ... are those a larger run from 0 gives them (default: 0)")
    lib.add_argument("--set", action="append", default=[], metavar="FIELD=VALUE",
                     help="any other config field, say --set hidden=128 --set batch_size=64 (repeatable; "
                          "recorded with the run's configs in metrics.json)")
    arm_flags(lib)
    common(lib, "library", f"a multiple of {reacher.EPISODE_LENGTH} (an episode), at most {inputs.RANGES['steps'][1]}")

    sw = sub.add_parser("sweep", help="every cell of a grid of config values, every agent and seed, in one program")
    sw.add_argument("--agents", default="representation,reward",
                    help=f"comma-separated agents from {', '.join(config.AGENTS)}, or all (default: representation,reward)")
    sw.add_argument("--set", action="append", default=[], metavar="FIELD=V1,V2,...",
                    help="a config field and its values, say --set lambda_aux=0,0.1,1 (repeatable: the grid is every "
                         f"combination, at most {inputs.MAX_CELLS} cells; d and hidden make groups of their own)")
    sw.add_argument("--seeds", type=_count("seeds"), help=f"number of seeds in {_range('seeds')} (default: the preset's)")
    sw.add_argument("--then", choices=["transfer"], help="then transfer every cell's library (with --family)")
    sw.add_argument("--family", choices=["goal", "speed"],
                    help="the tasks --then transfer learns: goal (8 new goals) or speed (8 speed tasks)")
    arm_flags(sw, sweep=True)
    common(sw, "library", f"a multiple of {reacher.EPISODE_LENGTH} (the transfer: the preset's)", video=False)

    tr = sub.add_parser("transfer", help="learn new task vectors on a stored library and act by GPI")
    tr.add_argument("--family", choices=["goal", "speed"],
                    help="a task family of the paper: goal (8 new goals) or speed (8 speed tasks)")
    tr.add_argument("--goal", type=_pair("goal"), action="append", default=[], metavar="X,Y",
                    help="a goal-reaching task of your own (metres, at a distance from the arm's base in "
                         "[{:.3f}, {:.3f}] for the bundled arm, what it reaches; repeatable)".format(*reacher.ENV.reach))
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
    tr.add_argument("--w-fit", choices=["adam", "lstsq"],
                    help="how w' is fitted (the paper does not say): lstsq, ridge regression of r on phi over the "
                         "agent's transitions from running sums (the default: our choice, by the w' study in "
                         "results/w-study/), or adam on L_r (the default with --w-lr)")
    tr.add_argument("--w-lr", type=_positive("--w-lr"),
                    help="Adam's learning rate of w' (implies --w-fit adam; default: the library's 5e-4, the "
                         "paper's one rate); the fine-tuned skills and the learner from scratch keep theirs")
    tr.add_argument("--set", action="append", default=[], metavar="FIELD=VALUE",
                    help="a config field of every transferring agent, say --set batch_size=64 (repeatable; "
                         "not the networks, which the library fixes)")
    arm_flags(tr, "the arm the library was trained on, which --arm edits; another arm transfers its skills across "
                  "dynamics")
    common(tr, "transfer", f"a multiple of {inputs.TRANSFER_RANDOM_STEPS} above {inputs.TRANSFER_RANDOM_STEPS} "
                           f"(its random steps come first), at most {inputs.RANGES['steps'][1]}")

    proto = sub.add_parser("protocol", help="the paper's whole protocol in one run: libraries, figures, transfers, REPORT.md")
    proto.add_argument("--preset", choices=list(config.PRESETS), default="quick", help=PRESET_HELP)
    proto.add_argument("--out", type=pathlib.Path, help="output folder (default: runs/protocol-PRESET)")
    run_flags(proto, "delete this protocol's outputs in --out (nothing else there) and start again",
              "continue a killed run: finished phases are kept, the phase in flight resumes from its last chunk")
    arm_flags(proto)
    proto.add_argument("--until", choices=["libraries", "figures", "transfers"],
                       help="stop after this phase, libraries, figures or transfers (say, the libraries on a GPU); "
                            "--resume runs the rest, here or elsewhere")

    show = sub.add_parser("show", help="greedy episodes of a stored library's (or transfer's) agents as an animated GIF")
    show.add_argument("--library", type=pathlib.Path,
                      help=f"library run folder (default: the transfer's library, else the newest library-* under {DEFAULT_OUT})")
    show.add_argument("--transfer", type=pathlib.Path, help="a transfer run folder: act on its tasks by GPI with its w'")
    show.add_argument("--agent", action="append", default=[], help="an agent to draw, one row each (repeatable; default: all)")
    show.add_argument("--seed", type=int, default=0, help="the seed shown (default: 0)")
    show.add_argument("--family", choices=["library", "goal", "speed"],
                      help="the tasks drawn: the library's own (library, the default), or a transfer's family (goal or "
                           "speed)")
    show.add_argument("--goal", type=_pair("goal"), action="append", default=[], metavar="X,Y",
                      help="draw only this task of the transfer (repeatable), as --speed and --tasks")
    show.add_argument("--speed", type=_pair("speed vector"), action="append", default=[], metavar="M1,M2",
                      help="draw only this speed task of the transfer (repeatable)")
    show.add_argument("--tasks", type=pathlib.Path, metavar="FILE", help="draw only the tasks of this task file")
    arm_flags(show, "the arm the library or transfer ran on, which --arm edits")
    show.add_argument("--out", type=pathlib.Path, metavar="FILE",
                      help="the GIF (default: show-seedN.gif in the transfer's or library's run folder, beside "
                           "the show.gif its own command drew)")

    fig = sub.add_parser("figures", help="Figures 5 and 6 from a library with and without auxiliary tasks (the paper's: d = 8)")
    fig.add_argument("--library", type=pathlib.Path,
                     help="library run folder (default: OUT/library-d8, else the newest library under OUT with both "
                          "agents, say the main job's library-d32)")
    fig.add_argument("--seed", type=int, default=0, help="the seed shown (default: 0)")
    arm_flags(fig, "the arm the library was trained on, which --arm edits")
    fig.add_argument("--out", type=pathlib.Path, default=DEFAULT_OUT,
                     help="the folder whose library is read without --library (default: runs); the figures "
                          "are written in the library's folder, under figures/")
    return parser


def transfer_tasks(args, env=reacher.ENV) -> tasks_lib.TaskSet:
    """The tasks of --family, or of --goal, --speed and --tasks (named after them), in ``env``."""
    try:
        custom = [(task_inputs.task_from_spec({"goal": [x, y]}, env, "--goal"), f"goal({x:g},{y:g})")
                  for x, y in args.goal]
        custom += [(task_inputs.task_from_spec({"speed": [m1, m2]}, env, "--speed"), f"speed({m1:g},{m2:g})")
                   for m1, m2 in args.speed]
        if args.tasks is not None:
            custom += task_inputs.tasks_from_file(args.tasks, env)
    except ValueError as err:
        raise UsageError(str(err))
    if custom and args.family:
        raise UsageError("give either --family or tasks of your own (--goal, --speed, --tasks), not both")
    if custom:
        return tasks_lib.custom(tasks_lib.stack([t for t, _ in custom]), [name for _, name in custom])
    if not args.family:
        raise UsageError("transfer needs --family goal|speed or tasks of your own (--goal, --speed, --tasks)")
    return tasks_lib.named_family(args.family, env)
