"""Rewrite run folders written by older sfjax in today's formats, once.

    python experiments/migrate_results.py FOLDER [FOLDER ...]

Every JSON file under each FOLDER that has no digest of its contents gets one (what
``sfjax.storage.rundir.read_json`` checks), and a sweep's sweep-phases.json, once a plain list of the
finished phases, becomes {"done": [...]}. Orbax's files inside checkpoints are not touched. A file that already carries a digest is left alone; a
file that is not JSON is reported and left alone. Nothing else changes: the numbers stay as written.
"""

from __future__ import annotations

import json
import pathlib
import sys

from sfjax.storage import rundir


def migrate(path: pathlib.Path) -> bool:
    """Give one file a digest if it has none; True if it was rewritten."""
    data = json.loads(path.read_text())
    if isinstance(data, list):
        data = {"done": data}
    elif rundir.DIGEST in data:
        return False
    rundir.write_json(path, data)
    return True


def main(folders: list[str]) -> int:
    if not folders:
        print(__doc__.strip().splitlines()[2].strip(), file=sys.stderr)
        return 2
    changed = 0
    for folder in map(pathlib.Path, folders):
        for path in sorted(folder.rglob("*.json")):
            if any((parent / "_CHECKPOINT_METADATA").exists() for parent in path.parents):
                continue  # orbax's own files, inside a checkpoint
            try:
                changed += migrate(path)
            except ValueError as err:
                print(f"{path}: not JSON ({err}); left alone", file=sys.stderr)
    print(f"{changed} files given a digest")
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
