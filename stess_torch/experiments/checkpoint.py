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
"""

from __future__ import annotations

import dataclasses
import os
import random
from pathlib import Path

import numpy as np
import torch

from ..errors import CheckpointError

CHECKPOINT = "checkpoint.pt"
LOGS = "checkpoint_logs"
VERSION = 1
_OBJECTS = ("policy", "learner")  # saved through their own state_dict




def atomic_save(obj, path: Path) -> None:
    """torch.save to ``path`` via a temporary file and a rename: never a half-written file."""
    path = Path(path)
    tmp = path.with_name(path.name + ".tmp")
    torch.save(obj, tmp)
    os.replace(tmp, path)


def _split(trial) -> tuple[dict, dict]:
    """A trial's (scalar records, list records)."""
    scalars, lists = {}, {}
    for f in dataclasses.fields(trial):
        if f.name in _OBJECTS:
            continue
        v = getattr(trial, f.name)
        (lists if isinstance(v, list) else scalars)[f.name] = v
    return scalars, lists


def _rng_state() -> dict:
    return {"torch": torch.get_rng_state(), "numpy": np.random.get_state(), "python": random.getstate()}


def _set_rng_state(state: dict) -> None:
    torch.set_rng_state(state["torch"])
    np.random.set_state(state["numpy"])
    random.setstate(state["python"])


def read_checkpoint(path: Path) -> dict:
    """A checkpoint file's dict; CheckpointError naming the file if it is missing, foreign or damaged."""
    path = Path(path)
    if not path.exists():
        raise CheckpointError(f"resume: no {path.name} in {path.parent}")
    try:
        return torch.load(path, weights_only=False)
    except Exception as e:  # a foreign or damaged file: say which
        raise CheckpointError(f"resume: cannot read {path}: {e}") from e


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
        for t, rec in zip(trials, state["trials"]):
            for k, v in rec["scalars"].items():
                setattr(t, k, v)
            for k in rec["lengths"]:
                getattr(t, k).clear()
            t.learner.load_state_dict(rec["learner"])
            t.policy.load_state_dict(rec["policy"])
        # Logs of iterations 1..iteration; a later one was written before a kill cut its checkpoint.
        for i in range(1, state["iteration"] + 1):
            f = self.logs / f"iter_{i:06d}.pt"
            if not f.exists():
                raise CheckpointError(f"resume: log {f} of iteration {i} is missing")
            chunk = torch.load(f, weights_only=False)
            for t in trials:
                for k, v in chunk[t.index].items():
                    getattr(t, k).extend(v)
        for t, rec in zip(trials, state["trials"]):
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
