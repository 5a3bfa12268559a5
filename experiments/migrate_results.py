"""Rewrite run folders written by older sfjax in today's formats, once.

    python experiments/migrate_results.py FOLDER [FOLDER ...]

Under each FOLDER:
- every JSON file without a digest of its contents gets one (what ``files.read_json`` checks);
  a sweep's sweep-phases.json, once a plain list of its finished phases, becomes {"done": [...]};
- metrics.json entries keyed by display name alone get their agent and role ("AGENT fine-tuned"
  is that agent's "finetuned" role, "from scratch" the learner from scratch, a plain name a
  library's agent in a library folder and a GPI agent in a transfer's);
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
reported and left alone. The numbers stay as written.
"""

from __future__ import annotations

import json
import pathlib
import sys

import orbax.checkpoint as ocp

from sfjax import config
from sfjax import tasks as tasks_lib
from sfjax.config import Config
from sfjax.envs import arm_models, reacher
from sfjax.storage import files, stored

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
            if isinstance(entry, dict) and "eval_return" in entry and "role" not in entry:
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
    if digested and json.dumps(data, sort_keys=True) == before:
        return False
    files.write_json(path, data)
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
    changed = 0
    for folder in map(pathlib.Path, folders):
        for marker in sorted(folder.rglob("_CHECKPOINT_METADATA")):
            if (marker.parent / "meta").is_dir():  # a library's or transfer's, not a run state's
                changed += migrate_checkpoint(marker.parent)
        for path in sorted(folder.rglob("*.json")):
            if any((parent / "_CHECKPOINT_METADATA").exists() for parent in path.parents):
                continue  # orbax's own files, inside a checkpoint
            try:
                changed += migrate_json(path)
            except ValueError as err:
                print(f"{path}: not JSON ({err}); left alone", file=sys.stderr)
    print(f"{changed} files rewritten in today's formats")
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
