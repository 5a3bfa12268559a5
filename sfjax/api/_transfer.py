"""Transfer by GPI from Python and the command line alike: ``transfer`` and ``load_transfer``."""

from __future__ import annotations

import dataclasses
import pathlib

import numpy as np

from sfjax import config
from sfjax import tasks as tasks_lib
import sfjax.api.inputs as inputs
import sfjax.api.task_inputs as task_inputs
from sfjax.api._folders import DEFAULT_OUT, claimed
from sfjax.api._library import load_library, recorded_env
from sfjax.api._views import final_video
from sfjax.config import AgentId
from sfjax.envs import arm_models
from sfjax.envs.base import Env
from sfjax.phases import transfer as transfer_lib
from sfjax.storage import layout
from sfjax.storage.metrics import AgentMetrics
from sfjax.storage.stored import Library, TransferAgents


@dataclasses.dataclass
class TransferResult:
    stored: TransferAgents  # the transferred agents: w' as each agent's "w", on the transfer's tasks
    metrics: dict[AgentId, AgentMetrics]  # eval_return (seeds, evaluations, tasks), ... of every agent
    path: pathlib.Path | None = None  # its run folder; None where it was kept in memory

    def returns(self) -> dict[str, np.ndarray]:
        """Each agent's final greedy return per task, averaged over seeds, by display name."""
        return {a.name: m.final_return.mean(0) for a, m in self.metrics.items()}


def task_set(tasks, env: Env) -> tasks_lib.TaskSet:
    """A family's name ("goal", "speed"), a named TaskSet, a family (a stacked Task:
    ``sfjax.tasks.stack``), one Task or a list of them, as a TaskSet whose goals the env's arm
    reaches; tasks of one's own are named after their digest, so that other tasks make a run
    folder of their own. An InputError for anything else."""
    if isinstance(tasks, str):
        try:
            return tasks_lib.named_family(tasks, env)
        except ValueError as err:
            raise inputs.InputError(str(err)) from None
    if isinstance(tasks, (list, tuple)) and tasks and all(isinstance(t, tasks_lib.Task) for t in tasks):
        tasks = tasks_lib.stack(list(tasks))
    if isinstance(tasks, tasks_lib.Task) and np.ndim(tasks.speed) == 1:  # one task, not a family
        tasks = tasks_lib.stack([tasks])
    if not isinstance(tasks, (tasks_lib.Task, tasks_lib.TaskSet)) or np.ndim(getattr(tasks, "tasks", tasks).speed) != 2:
        raise inputs.InputError(f"tasks: a family's name (goal, speed), sfjax.tasks.stack([...]) of tasks, one task or a "
                                f"list of them, got {type(tasks).__name__}")
    if isinstance(tasks, tasks_lib.Task):
        tasks = tasks_lib.custom(tasks, [f"custom{i}" for i in range(tasks_lib.num_tasks(tasks))])
    task_inputs.check_reach(tasks.tasks, env, "tasks")
    return tasks


def transfer(library: Library | str | pathlib.Path, tasks: str | tasks_lib.TaskSet | tasks_lib.Task, *,
             steps: int | None = None, preset: str = "quick", finetune: bool = False, w_fit: str | None = None,
             w_lr: float | None = None, baselines: bool = True, out: str | pathlib.Path | None = DEFAULT_OUT,
             force: bool = False, resume: bool = False, resume_any_code: bool = False, video: bool = True,
             drop_state: bool = False, progress: bool | str = True, log: str = "tensorboard", env: Env | None = None,
             command: list[str] | None = None, **fields) -> TransferResult:
    """GPI transfer of every agent of ``library`` (a Library, or its run folder) in ``env`` (unless
    given, the arm the library was trained on; another arm transfers its skills across dynamics)
    to ``tasks`` (see ``task_set``), only w' learnt (and, with ``finetune``, one new skill per
    task), for ``steps`` (the preset's unless given). ``w_fit``: "lstsq" (the default,
    ``config.TRANSFER_W_FIT``) or "adam" (the default with ``w_lr``, Adam's rate). ``baselines``:
    the learner from scratch, both reward-prediction errors and the best single skill's returns.
    ``out``: the run folder ``out/transfer-<tasks>-d<d>...`` is claimed, checkpointed and written
    as ``train_library``'s is (``force``, ``resume``, ``video``, ``drop_state``, ``log`` alike); None keeps the
    result in memory alone, with no live curves. ``fields``: Config fields of every transferring agent, say batch_size=64."""
    if not isinstance(library, Library):
        library = load_library(library, env)
    elif env is not None:
        library = dataclasses.replace(library, env=env)
    task_set_ = task_set(tasks, library.env)
    steps = inputs.transfer_steps(inputs.preset(preset).transfer_steps if steps is None else steps)
    if w_fit == "lstsq" and w_lr is not None:
        raise inputs.UsageError("--w-lr sets Adam's learning rate of w'; --w-fit lstsq fits w' without it: pass one "
                                "of them")
    if w_fit not in (None, "adam", "lstsq"):
        raise inputs.InputError(f"w_fit must be adam or lstsq, got {w_fit!r}")
    w_fit = w_fit or ("adam" if w_lr is not None else config.TRANSFER_W_FIT)
    inputs.check_fields("transfer", fields, inputs.TRANSFER_NOT_SETTABLE)
    inputs.log_kind(log)
    inputs.transfer_overrides(library.configs.values(), fields)
    options = dict(steps=steps, finetune=finetune, w_fit=w_fit, w_lr=w_lr, overrides=fields, scratch=baselines)
    if out is None:
        result, = transfer_lib.train_transfers([transfer_lib.Spec("", library, task_set_.tasks, options)], progress,
                                               measured=baselines)
        return TransferResult(result.as_stored(library, task_set_), result.metrics)
    if library.path is None:
        raise inputs.UsageError("a library kept in memory has no run folder for its transfer to name: pass out=None, "
                                "or a library loaded from its run folder")
    settings = {"library": str(library.path.parent), "library_digest": library.digest, "tasks": task_set_.name,
                "steps": steps, "finetune": finetune, "w_fit": w_fit, "w_lr": w_lr, "overrides": fields,
                "baselines": baselines, "arm": arm_models.settings(library.env.arm)}
    named_fit = None if w_fit == config.TRANSFER_W_FIT else w_fit  # folders name a fit other than the default
    run_dir = pathlib.Path(out) / layout.transfer_name(library.d, task_set_.name, finetune, named_fit, w_lr, fields,
                                                         library.env.name)
    with claimed(run_dir, "transfer", settings, force, resume, resume_any_code, command, finished=layout.PARAMS,
                 drop_state=drop_state):
        result = transfer_lib.run_transfer(library, task_set_, run_dir, options, progress=progress, command=command,
                                           measured=baselines, any_code=resume_any_code, log=log)
        if video:
            final_video(result.traces, run_dir, task_set_, tasks_lib.num_tasks(library.tasks), library.env,
                        lambda: load_transfer(run_dir, library.env, library.path.parent))
    return TransferResult(result.as_stored(library, task_set_), result.metrics, run_dir)


def load_transfer(run_dir: str | pathlib.Path, env: Env | None = None,
                  library: str | pathlib.Path | None = None) -> TransferAgents:
    """A transfer run folder's stored agents, acting by the skills of the library it transferred
    from (its run folder as the transfer recorded it, unless ``library``), in ``env`` (unless
    given, the arm the transfer ran on)."""
    return transfer_lib.load_transferred(pathlib.Path(run_dir), env or recorded_env(run_dir),
                                         None if library is None else pathlib.Path(library))
