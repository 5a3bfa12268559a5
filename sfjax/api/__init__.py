"""sfjax's one front door, for notebooks, scripts and the command line (``python -m sfjax.run``
parses its flags and calls these): train a library, transfer it, sweep configs, run the whole
protocol, look at what they stored.

    from sfjax import api, tasks
    library = api.train_library(["representation"], seeds=2, steps=3_000, out="runs/api")
    new_tasks = tasks.stack([tasks.goal_task(0.1, 0.08), tasks.speed_task(1.0, 1.0)])
    result = api.transfer(library, new_tasks, steps=2_000, out="runs/api")
    print(result.returns())  # {agent: final greedy return per task, mean over seeds}
    api.show(result, "runs/api/transfer.gif")

Every value is checked before anything compiles (``inputs``, ``task_inputs``: a ValueError of one
line); every run folder is claimed, checkpointed and written as the command line's are.
"""

from sfjax.api._folders import DEFAULT_OUT, latest_library
from sfjax.api._library import load_library, recorded_env, train_library
from sfjax.api._sweep import protocol, sweep
from sfjax.api._transfer import TransferResult, load_transfer, task_set, transfer
from sfjax.api._views import figures, figures_library, show
from sfjax.config import AgentId
from sfjax.envs.reacher import make_env
from sfjax.storage.metrics import AgentMetrics
from sfjax.storage.stored import Library, TransferAgents

__all__ = ["DEFAULT_OUT", "AgentId", "AgentMetrics", "Library", "TransferAgents", "TransferResult", "figures",
           "figures_library",
           "latest_library", "load_library", "load_transfer", "make_env", "protocol", "recorded_env", "show", "sweep", "task_set",
           "train_library", "transfer"]
