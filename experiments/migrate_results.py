"""Rewrite run folders written by older sfjax in today's formats, once.

    python experiments/migrate_results.py FOLDER [FOLDER ...]

Under each FOLDER:
- every JSON file without a digest of its contents gets one (what ``files.read_json`` checks);
  a sweep's sweep-phases.json, once a plain list of its finished phases, becomes {"done": [...]};
- metrics.json entries keyed by display name alone get their agent and role ("AGENT fine-tuned"
  is that agent's "finetuned" role, "from scratch" the learner from scratch, a plain name a
  library's agent in a library folder and a GPI agent in a transfer's);
- metrics.json files that hold their curves (training episodes' returns, tasks and losses; the
  greedy and random evaluations) move them to curves.npz beside them, as float32 (the values they
  held), and write their other float32 arrays as the shortest decimals that read back as the same
  float32; every value is read back and compared;
- every JSON file is written as today's writer writes it (a line per key and per row);
- a PNG that is not of 256 colours is saved again as one, as today's plots are (``plots.save``);
- metrics.json headers (and run.json settings) without the arm their run ran get the bundled
  arm's record, which every run before they recorded it ran;
- a protocol.json phase without its device and commit takes those of its run folder's provenance,
  and one without the folders it wrote gets those the protocol always wrote there; its
  "compile_s", once the first chunk's wall time, is renamed "first_chunk_s" (the compile alone
  was not measured then);
- a library or transfer checkpoint of format 1 to 3 (before ``Config.forced``: trained unforced;
  2 stored no loss weights, 1 one config for all agents: the agent's name gives the rest), or of
  format 4 without its digests, is saved again in today's format, as it was trained.
Orbax's own files inside checkpoints are not touched otherwise; a file that is not JSON is
reported and left alone. The numbers stay as written; the script says how many it moved and that
each read back equal.
"""

from __future__ import annotations

import json
import pathlib
import sys

import numpy as np
import orbax.checkpoint as ocp
from PIL import Image

from sfjax import config
from sfjax import tasks as tasks_lib
from sfjax.config import Config
from sfjax.envs import arm_models, reacher
from sfjax.storage import files, metrics, stored
from sfjax.views import plots

PHASE_FOLDERS = {"libraries": "library-d32", "transfers": "transfer-goal-d32-finetune"}  # a protocol phase's first folder
# the folders each protocol phase always wrote, [d, kind, folder], for logs written before they recorded them
WROTE = {"libraries": [[d, "library", f"library-d{d}"] for d in (32, 8)],
         "figures": [[d, "figures", f"library-d{d}/figures"] for d in (32, 8)],
         "transfers": [[d, family, f"transfer-{family}-d{d}-finetune"] for d in (32, 8) for family in ("goal", "speed")]}


def agent_of(name: str, plain_role: str) -> dict:
    """The agent and role a display name of an older metrics.json names."""
    if name == config.SCRATCH:
        return {"agent": "representation", "role": "scratch"}
    if name.endswith(config.FINETUNED):
        return {"agent": name.removesuffix(config.FINETUNED), "role": "finetuned"}
    return {"agent": name, "role": plain_role}


def configs_of(meta: dict) -> dict:
    """Each agent's config, as a checkpoint meta of formats 1 to 4 stores it, in format 4's."""
    unforced = {"forced": False} if meta["format"] < 4 else {}
    if meta["format"] == 1:
        configs = config.agent_configs(Config(**meta["config"], **unforced), meta["agents"])
    else:
        named = lambda agent: config.AGENTS.get(agent, {}) if meta["format"] == 2 else {}  # 2 stored no loss weights
        configs = {agent: Config(**{**named(agent), **c, **unforced}) for agent, c in meta["configs"].items()}
    return configs


def _float32_if_exact(x: np.ndarray) -> np.ndarray:
    """A float array as float32 where every value is one (as every curve a run records is)."""
    if x.dtype.kind != "f" or not np.array_equal(x.astype(np.float32), x, equal_nan=True):
        return x
    return x.astype(np.float32)


def lean_metrics(path: pathlib.Path, data: dict) -> None:
    """A metrics.json whose entries hold their curves, written by today's writer (the curves in
    curves.npz), every array read back equal (counted in MOVED), or a ValueError."""
    entries = {name: data.pop(name) for name in [n for n, e in data.items() if isinstance(e, dict) and "eval_return" in e]}
    data.pop("loss_columns", None)
    by_agent = {}
    for entry in entries.values():
        arrays = {k: _float32_if_exact(np.asarray(v)) if isinstance(v, list) else v for k, v in entry.items()}
        agent, m = metrics.from_json(arrays, {k: np.asarray(entry[k]) for k in metrics.CURVES})
        by_agent[agent] = m
    metrics.write_metrics(path, by_agent, data)
    for agent, m in metrics.read_metrics(path).items():
        for k, v in ((k, v) for k, v in entries[agent.name].items() if isinstance(v, list)):
            back = getattr(m, k) if hasattr(m, k) else getattr(m.measured, k)
            if not np.array_equal(back, np.asarray(v, np.float64), equal_nan=True):
                raise ValueError(f"{path}: {agent.name}'s {k} did not read back as it was")
            MOVED[k not in metrics.CURVES] += np.size(v)


def migrate_json(path: pathlib.Path) -> bool:
    """One JSON file in today's format; True if it was rewritten."""
    data = json.loads(path.read_text())
    if isinstance(data, list):
        data = {"done": data}
    digested = data.pop(files.DIGEST, None) is not None
    before = json.dumps(data, sort_keys=True)
    if path.name == "metrics.json":
        plain_role = "gpi" if (path.parent / "params").is_dir() or path.parent.name.startswith("transfer") else "library"
        for name, entry in data.items():
            if isinstance(entry, dict) and "eval_steps" in entry and "role" not in entry:
                entry.update(agent_of(name, plain_role))
        if "provenance" in data and "arm" not in data:  # every run before runs recorded theirs ran the bundled arm
            data["arm"] = reacher.ENV.arm
            if "library_digest" in data:
                data["library_arm"] = reacher.ENV.arm
    if path.name == "run.json" and "arm" not in data.get("settings", {"arm": None}):
        data["settings"]["arm"] = arm_models.settings(reacher.ENV.arm)
    if path.name == "protocol.json":
        for name, phase in data.get("phases", {}).items():
            if "first_chunk_s" not in phase and "compile_s" in phase:  # it held the first chunk's wall time
                phase["first_chunk_s"] = phase.pop("compile_s")
            if "folders" not in phase:
                phase["folders"] = [entry for entry in WROTE.get(name, []) if (path.parent / entry[2]).is_dir()]
            if "device" not in phase:
                source = path.parent / PHASE_FOLDERS.get(name, "") / "metrics.json"
                prov = json.loads(source.read_text())["provenance"] if name in PHASE_FOLDERS and source.exists() else {}
                phase.update({k: prov.get(k, "not recorded") for k in ("device", "commit")})
    if path.name == "metrics.json" and any(isinstance(e, dict) and "eval_return" in e for e in data.values()):
        lean_metrics(path, data)
        return True
    if digested and json.dumps(data, sort_keys=True) == before and path.read_text() == files.json_text(data):
        return False
    files.write_json(path, data)
    return True


MOVED = [0, 0]  # values moved from metrics.json to curves.npz, and those left there, read back equal


def migrate_png(path: pathlib.Path) -> bool:
    """A PNG saved again in 256 colours, as today's plots are; True if it was."""
    with Image.open(path) as image:
        if image.mode == "P":
            return False
        image.load()
    with files.replaced(path) as tmp:
        plots.save_palette(image, tmp)
    return True


def migrate_checkpoint(path: pathlib.Path) -> bool:
    """A library or transfer checkpoint of an older format saved again in today's; True if it was."""
    with ocp.Checkpointer(ocp.CompositeCheckpointHandler()) as ckpt:
        meta = ckpt.restore(path, args=ocp.args.Composite(meta=ocp.args.JsonRestore())).meta
        if stored.current(meta) or "agents" not in meta:
            return False
        params = ckpt.restore(path, args=ocp.args.Composite(params=ocp.args.StandardRestore())).params
    library = stored.Library(params={a: params[a] for a in meta["agents"]}, configs=configs_of(meta), seeds=meta["seeds"],
                             family=meta["family"], tasks=tasks_lib.from_json(meta["tasks"]),
                             first_seed=meta.get("first_seed", 0))
    stored.save(path, library)  # a transfer's meta has the same fields as a library's
    return True


def main(folders: list[str]) -> int:
    if not folders:
        print(__doc__.strip().splitlines()[2].strip(), file=sys.stderr)
        return 2
    changed, MOVED[:] = 0, [0, 0]
    for folder in map(pathlib.Path, folders):
        for marker in sorted(folder.rglob("_CHECKPOINT_METADATA")):
            if (marker.parent / "meta").is_dir():  # a library's or transfer's, not a run state's
                changed += migrate_checkpoint(marker.parent)
        for path in sorted(folder.rglob("*.json")):
            if any((parent / "_CHECKPOINT_METADATA").exists() for parent in path.parents):
                continue  # orbax's own files, inside a checkpoint
            try:
                changed += migrate_json(path)
            except json.JSONDecodeError as err:
                print(f"{path}: not JSON ({err}); left alone", file=sys.stderr)
        changed += sum(migrate_png(path) for path in sorted(folder.rglob("*.png")))
    print(f"{changed} files rewritten in today's formats")
    if any(MOVED):
        print(f"{MOVED[0]} values of curves moved from metrics.json to curves.npz and {MOVED[1]} values of other "
              "arrays rewritten in metrics.json, each read back equal to the value it held")
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
