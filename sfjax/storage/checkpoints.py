"""Run states on disk with orbax: a phase's whole training state after every chunk, to resume from.

Every saved array has a CRC-32 stored beside it (in the checkpoint's ``integrity`` item, with the
code that wrote it), checked on load: a flipped bit is refused, never restored as data. The same
digests guard stored libraries (``sfjax.storage.stored``).
"""

from __future__ import annotations

import json
import pathlib
import sys

import jax
import jax.numpy as jnp
import numpy as np
import orbax.checkpoint as ocp

from sfjax.storage import files, locks, metrics, rundir
from sfjax.storage.files import digests, mismatch


class CheckpointError(ValueError):
    """A run checkpoint that is partial, corrupt or written by another config."""


class DamagedCheckpoint(CheckpointError):
    """A checkpoint that cannot be read back as written: partial, or an array unlike its digest."""


def brief(err: BaseException) -> str:
    """An error from orbax or tensorstore in one short line (their texts can run to pages)."""
    first = (str(err).strip().splitlines() or [""])[0]
    return f"{type(err).__name__}: {first[:200]}{'...' if len(first) > 200 else ''}"


def _is_key(x) -> bool:
    return hasattr(x, "dtype") and jax.dtypes.issubdtype(x.dtype, jax.dtypes.prng_key)


class RunCheckpoints:
    """The whole training state of a phase (parameters, optimiser, target network, buffer, env
    states, keys, step) and its metrics so far, saved atomically by orbax after each chunk.

    ``meta`` (the config and what else must match) is stored beside; restoring under another
    meta raises a CheckpointError that names the differing fields. The ``integrity`` item holds
    each array's digest and the code and host that wrote it: ``restore_latest`` falls back from a
    damaged checkpoint to the one before, and refuses one written by other code unless ``any_code``.
    """

    def __init__(self, path: pathlib.Path, meta: dict, any_code: bool = False):
        self.path = pathlib.Path(path).absolute()
        self.meta = json.loads(json.dumps(meta))  # as JSON will give it back
        self.any_code = any_code
        self.pending_bytes = 0  # the size of the save in flight, for a message if it fails
        self.manager = ocp.CheckpointManager(
            self.path, options=ocp.CheckpointManagerOptions(max_to_keep=2, create=True),
            item_names=("state", "history", "meta", "integrity"),  # "metrics" is reserved by orbax
        )

    def latest_chunk(self) -> int | None:
        return self.manager.latest_step()

    @staticmethod
    def _flat(tree) -> dict:
        """Leaves by path, typed PRNG keys as their raw data, without the empty arrays orbax
        refuses (MJX data has some)."""
        leaves = jax.tree_util.tree_flatten_with_path(tree)[0]
        raw = lambda x: jax.random.key_data(x) if _is_key(x) else x
        return {jax.tree_util.keystr(p): raw(x) for p, x in leaves if np.size(x) > 0}

    @staticmethod
    def _unflat(flat: dict, like):
        paths, treedef = jax.tree_util.tree_flatten_with_path(like)

        def leaf(path, x):
            saved = flat.get(jax.tree_util.keystr(path))
            if saved is None:
                return x
            # placed as the fresh state is (orbax commits what it restores, and a committed
            # input is another program to jit: a resumed run would compile its phase again)
            if not isinstance(x, jax.Array):  # host arrays (metrics so far), written into later
                return np.array(saved)
            saved = np.asarray(saved)
            saved = jax.device_put(saved, x.sharding) if x.committed else jnp.asarray(saved)
            return jax.random.wrap_key_data(saved, impl=jax.random.key_impl(x)) if _is_key(x) else saved

        return jax.tree_util.tree_unflatten(treedef, [leaf(p, x) for p, x in paths])

    def _written(self, call) -> None:
        """Run an orbax call that writes (or waits for a write), its failure to write one line."""
        try:
            call()
        except Exception as err:
            why = files.write_failure(err)
            if why is None:
                raise
            raise files.WriteError(f"cannot write the checkpoint under {self.path}: {why} (a checkpoint "
                                    f"needs about {self.pending_bytes / 2**20:,.0f} MiB); free space and "
                                    "continue with --resume") from None

    def save(self, chunk: int, state, history, timing: dict | None = None) -> None:
        """Start writing the chunk's checkpoint; orbax writes it in a thread while the next chunk
        trains (the next save, or close, waits for it). It writes host copies, so that the next
        chunk may donate the state's buffers and the runner fill in the metrics array. ``timing``:
        the run's wall time so far, which a resume adds to (kept with the integrity record)."""
        locks.check_held(self.path)
        host = lambda tree: jax.tree.map(np.array, jax.device_get(self._flat(tree)))
        state, history = host(state), host(history)
        integrity = {"state": digests(state), "history": digests(history), "meta": files.json_digest(self.meta),
                     "code": metrics.running_code(), "host": metrics.host(), "timing": timing or {}}
        self._written(self.manager.wait_until_finished)  # the previous save's failure, named as its own
        self.pending_bytes = sum(x.nbytes for x in (*state.values(), *history.values()))
        self._written(lambda: self.manager.save(chunk, args=ocp.args.Composite(
            state=ocp.args.StandardSave(state), history=ocp.args.StandardSave(history),
            meta=ocp.args.JsonSave(self.meta), integrity=ocp.args.JsonSave(integrity))))

    def _restore_json(self, chunk: int, item: str) -> dict:
        try:
            return getattr(self.manager.restore(chunk, args=ocp.args.Composite(**{item: ocp.args.JsonRestore()})), item)
        except Exception as err:
            raise DamagedCheckpoint(f"checkpoint {self.path}/{chunk} is partial or corrupt ({brief(err)})") from None

    def restore(self, chunk: int, like_state, like_metrics):
        """(state, metrics, the integrity record: the code and host that wrote it) of ``chunk``."""
        meta = self._restore_json(chunk, "meta")
        integrity = self._restore_json(chunk, "integrity")
        if "meta" in integrity and integrity["meta"] != files.json_digest(meta):
            raise DamagedCheckpoint(f"checkpoint {self.path}/{chunk} is damaged: its meta does not match the digest "
                                    "saved with it")
        diff = rundir.differences(meta, self.meta)
        if diff:
            raise CheckpointError(f"checkpoint {self.path} was written by an incompatible run ({'; '.join(diff)}); "
                                  "resume with the flags it was started with (its run.json records them), or pick "
                                  "another --out (--force would delete it)")
        code = integrity.get("code", {})
        if code.get("source") != metrics.running_code()["source"] and not self.any_code:
            raise CheckpointError(
                f"checkpoint {self.path}/{chunk} was written by other code (sources {code.get('source')}, commit "
                f"{code.get('commit')}; now {metrics.running_code()['source']}, {metrics.running_code()['commit']}): its resume "
                "would not equal an uninterrupted run of either; pass --resume-any-code to go on anyway, or --force")
        abstract = lambda tree: jax.tree.map(ocp.utils.to_shape_dtype_struct, tree)
        try:
            out = self.manager.restore(chunk, args=ocp.args.Composite(
                state=ocp.args.StandardRestore(abstract(self._flat(like_state))),
                history=ocp.args.StandardRestore(abstract(self._flat(like_metrics)))))
        except Exception as err:
            raise DamagedCheckpoint(f"checkpoint {self.path}/{chunk} is partial or corrupt ({brief(err)})") from None
        for item in ("state", "history"):
            bad = mismatch(getattr(out, item), integrity.get(item, {}))
            if bad is not None:
                raise DamagedCheckpoint(f"checkpoint {self.path}/{chunk} is damaged: its {item} array {bad} does not "
                                        "match the digest saved with it")
        return self._unflat(out.state, like_state), self._unflat(out.history, like_metrics), integrity

    def restore_latest(self, like_state, like_metrics):
        """(chunk, state, metrics, integrity) of the newest checkpoint that reads back as written,
        with a warning naming each damaged one passed over, which is moved aside (to damaged-CHUNK,
        so that the run can write that chunk again); CheckpointError if none reads back."""
        damaged = []
        for chunk in sorted(self.manager.all_steps(), reverse=True):
            try:
                found = (chunk, *self.restore(chunk, like_state, like_metrics))
            except DamagedCheckpoint as err:
                print(f"sfjax: warning: {err}; trying the one before it", file=sys.stderr, flush=True)
                damaged.append(str(chunk))
                continue
            for bad in damaged:
                (self.path / bad).rename(self.path / f"damaged-{bad}")
                print(f"sfjax: warning: resuming from checkpoint {chunk}; the damaged {bad} is kept as "
                      f"{self.path}/damaged-{bad}", file=sys.stderr, flush=True)
            self.manager.reload()
            return found
        raise DamagedCheckpoint(f"every checkpoint under {self.path} is damaged (chunks {', '.join(damaged)}); "
                                "start again with --force")

    def close(self) -> None:
        self._written(self.manager.close)

