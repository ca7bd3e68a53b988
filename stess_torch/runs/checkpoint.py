"""Checkpoints of a run after every lockstep iteration, so that a killed run resumes exactly.

A run directory holds

- ``checkpoint.pt``: the iteration count, the resolved config, every trial's
  scalar records (flags, counters, minima), its learner's ``state_dict`` (θ,
  memory, RNG), its policy's ``state_dict``, the global RNG states and the
  runner's own extra state;
- ``checkpoint_logs/iter_XXXXXX.pt``: what each trial's list records (roll-out
  configurations, returns, ...) gained in that iteration. The logs only grow, so
  they are appended in pieces instead of rewriting every roll-out each time.

Both are written to a temporary file and renamed over the old one
(``os.replace`` is atomic), log first: a SIGKILL at any moment leaves the last
complete checkpoint, and logs of iterations after it are ignored on resume.

It is generic over the trial records: every dataclass field of a trial but
``policy`` and ``learner`` is saved, lists as logs, everything else as scalars.

Every file of a run directory is read back with :func:`load_run_file`, i.e.
``torch.load(weights_only=True)``: opening someone else's run never unpickles
arbitrary Python objects (that would run their code). So what is written holds
only tensors and plain containers: :func:`atomic_save` stores numpy arrays and
scalars as tagged tensors (:func:`load_run_file` turns them back) and OmegaConf
containers as plain dicts and lists.
"""

from __future__ import annotations

import dataclasses
import os
import pickle
import random
import re
from collections import OrderedDict
from pathlib import Path
from typing import Any

import numpy as np
import torch

from ..errors import CheckpointError

CHECKPOINT = "checkpoint.pt"
LOGS = "checkpoint_logs"
VERSION = 2   # 2: only weights_only-loadable content (numpy as tagged tensors); 1 pickled numpy objects
_OBJECTS = ("policy", "learner")  # saved through their own state_dict
_NDARRAY = "__ndarray__"          # key of a numpy array or scalar stored as a tensor


def _same_dict(original: dict, items: dict) -> dict:
    """``items`` as the kind of dict ``original`` was: a state_dict stays an OrderedDict with its _metadata."""
    if not isinstance(original, OrderedDict):
        return items
    out = OrderedDict(items)
    # Module versions that load_state_dict reads: torch sets them as an instance attribute, which
    # OrderedDict does not declare, so they are read and written through the instance's __dict__.
    attributes = vars(original)
    if "_metadata" in attributes:
        vars(out)["_metadata"] = attributes["_metadata"]
    return out


def to_safe(obj: Any) -> Any:
    """``obj`` with numpy arrays/scalars as tagged tensors and OmegaConf containers as plain ones.

    Recurses through dicts, lists and tuples; what comes out loads with
    ``torch.load(weights_only=True)`` as long as the rest is tensors and
    Python scalars, strings and None. :func:`from_safe` is the inverse.
    """
    if isinstance(obj, (np.ndarray, np.generic)):
        a = np.asarray(obj)
        if a.dtype.kind not in "biuf":   # strings, objects, ...: no tensor holds them
            raise CheckpointError(f"cannot store a numpy array of dtype {a.dtype} in a run file; "
                                  f"convert it to a list or a numeric array")
        return {_NDARRAY: torch.from_numpy(a.copy()), "scalar": isinstance(obj, np.generic)}
    if isinstance(obj, dict):
        return _same_dict(obj, {k: to_safe(v) for k, v in obj.items()})
    if isinstance(obj, (list, tuple)):
        out = [to_safe(v) for v in obj]
        return out if isinstance(obj, list) else tuple(out)
    if type(obj).__module__.startswith("omegaconf"):   # DictConfig / ListConfig: pickled as classes
        from omegaconf import OmegaConf

        return to_safe(OmegaConf.to_container(obj, resolve=True))
    return obj


def from_safe(obj: Any) -> Any:
    """Inverse of :func:`to_safe`: tagged tensors back to numpy arrays (or numpy scalars)."""
    if isinstance(obj, dict):
        if set(obj) == {_NDARRAY, "scalar"} and isinstance(obj[_NDARRAY], torch.Tensor):
            a = obj[_NDARRAY].numpy()
            return a[()] if obj["scalar"] else a
        return _same_dict(obj, {k: from_safe(v) for k, v in obj.items()})
    if isinstance(obj, list):
        return [from_safe(v) for v in obj]
    if isinstance(obj, tuple):
        return tuple(from_safe(v) for v in obj)
    return obj


def atomic_save(obj, path: Path) -> None:
    """torch.save ``to_safe(obj)`` to ``path`` via a temporary file and a rename: never a half-written file."""
    path = Path(path)
    tmp = path.with_name(path.name + ".tmp")
    torch.save(to_safe(obj), tmp)
    os.replace(tmp, path)


def load_run_file(path: Path) -> dict:
    """A run directory's ``.pt`` file (policy.pt, checkpoint.pt, a log) as a dict, never unpickling code.

    Loads with ``torch.load(weights_only=True)``: tensors and plain containers
    only. Raises :class:`CheckpointError` naming the file when it is missing,
    damaged, not a dict, or holds other Python objects (which are not unpickled).
    """
    path = Path(path)
    if not path.is_file():
        raise CheckpointError(f"no {path.name} in {path.parent}")
    try:
        obj = torch.load(path, map_location="cpu", weights_only=True)
    except pickle.UnpicklingError as e:
        # torch's message is several paragraphs; keep the culprit: "Unsupported global: GLOBAL os.system ..."
        m = re.search(r"GLOBAL ([\w.]+)", str(e))
        what = f" ({m.group(1)})" if m else ""
        raise CheckpointError(f"{path}: holds non-tensor Python objects{what} and will not be unpickled "
                              f"(it may come from an older stess_torch or another program)") from None
    except Exception as e:  # noqa: BLE001 - truncated, not a torch file, ...: say which file
        detail = str(e).strip().splitlines()[0] if str(e).strip() else type(e).__name__
        raise CheckpointError(f"{path}: cannot be read ({detail})") from None
    if not isinstance(obj, dict):
        raise CheckpointError(f"{path}: expected a dict, found a {type(obj).__name__}")
    return from_safe(obj)


def _split(trial) -> tuple[dict, dict]:
    """A trial's (scalar records, list records)."""
    scalars: dict[str, Any] = {}
    lists: dict[str, list[Any]] = {}
    for f in dataclasses.fields(trial):
        if f.name in _OBJECTS:
            continue
        v = getattr(trial, f.name)
        (lists if isinstance(v, list) else scalars)[f.name] = v
    return scalars, lists


def _rng_state() -> dict:
    # numpy's state is a tuple holding a uint32 array: atomic_save stores that as a tagged tensor.
    return {"torch": torch.get_rng_state(), "numpy": np.random.get_state(), "python": random.getstate()}


def _set_rng_state(state: dict) -> None:
    torch.set_rng_state(state["torch"])
    np.random.set_state(state["numpy"])
    random.setstate(state["python"])


def read_checkpoint(path: Path) -> dict:
    """A checkpoint file's dict; CheckpointError naming the file if it is missing, foreign, damaged or unsafe."""
    try:
        return load_run_file(path)
    except CheckpointError as e:
        raise CheckpointError(f"resume: {e}") from None


class Checkpointer:
    """Saves and restores a runner's trials in ``out_dir`` (see the module docstring)."""

    def __init__(self, out_dir: Path):
        self.out_dir = Path(out_dir)
        self.path = self.out_dir / CHECKPOINT
        self.logs = self.out_dir / LOGS
        self._saved_len: dict[int, dict[str, int]] = {}   # trial index -> list field -> entries saved

    def exists(self) -> bool:
        return self.path.exists()

    def save(self, iteration: int, trials, config: dict, extra: dict, wall_time_s: float,
             finished: bool = False) -> None:
        """Checkpoint after ``iteration`` completed iterations."""
        self.logs.mkdir(parents=True, exist_ok=True)
        chunk, records = {}, []
        for t in trials:
            scalars, lists = _split(t)
            done = self._saved_len.setdefault(t.index, {})
            chunk[t.index] = {k: v[done.get(k, 0):] for k, v in lists.items()}
            records.append({"scalars": scalars, "lengths": {k: len(v) for k, v in lists.items()},
                            "learner": t.learner.state_dict(), "policy": t.policy.state_dict()})
        atomic_save(chunk, self.logs / f"iter_{iteration:06d}.pt")
        atomic_save({"version": VERSION, "iteration": iteration, "config": config, "trials": records,
                     "rng": _rng_state(), "extra": extra, "wall_time_s": wall_time_s, "finished": finished},
                    self.path)
        for t in trials:
            self._saved_len[t.index] = {k: len(v) for k, v in _split(t)[1].items()}

    def load(self, trials) -> dict:
        """Restore ``trials`` (built from the same config) in place; returns the checkpoint dict."""
        state = read_checkpoint(self.path)
        if state.get("version") != VERSION:
            raise CheckpointError(f"resume: {self.path} has version {state.get('version')}, expected {VERSION}")
        if state.get("finished"):
            return state    # nothing to continue: the run directory is complete
        if len(state["trials"]) != len(trials):
            raise CheckpointError(f"resume: {self.path} holds {len(state['trials'])} trials, the config asks "
                                  f"for {len(trials)}")
        for t, rec in zip(trials, state["trials"], strict=True):
            for k, v in rec["scalars"].items():
                setattr(t, k, v)
            for k in rec["lengths"]:
                getattr(t, k).clear()
            t.learner.load_state_dict(rec["learner"])
            try:
                t.policy.load_state_dict(rec["policy"])
            except RuntimeError as e:   # another policy under the run's policy.name in this process
                raise CheckpointError(f"resume: {self.path}: trial {t.index}'s saved policy does not fit the "
                                      f"{type(t.policy).__name__} built now: {str(e).splitlines()[0]}") from None
        # Logs of iterations 1..iteration; a later one was written before a kill cut its checkpoint.
        for i in range(1, state["iteration"] + 1):
            f = self.logs / f"iter_{i:06d}.pt"
            if not f.exists():
                raise CheckpointError(f"resume: log {f} of iteration {i} is missing")
            chunk = read_checkpoint(f)
            for t in trials:
                for k, v in chunk[t.index].items():
                    getattr(t, k).extend(v)
        for t, rec in zip(trials, state["trials"], strict=True):
            for k, n in rec["lengths"].items():
                if len(getattr(t, k)) != n:
                    raise CheckpointError(f"resume: trial {t.index} {k} has {len(getattr(t, k))} entries in the "
                                          f"logs, the checkpoint says {n}")
            self._saved_len[t.index] = dict(rec["lengths"])
        _set_rng_state(state["rng"])
        return state

    def remove_logs(self) -> None:
        """Drop the per-iteration logs (the finished run's files hold them all)."""
        if self.logs.exists():
            for f in self.logs.iterdir():
                f.unlink()
            self.logs.rmdir()
