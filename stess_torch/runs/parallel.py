"""An experiment's trials split over worker processes and merged into one run directory.

Trials are independent: trial i uses seed + i and its own learner RNG, and a
trial's roll-outs do not depend on which other trials share its batch. So
``workers=N`` splits the trials into N contiguous shards and runs each in a
spawned process (one torch thread each), as a runner over those trial indices:

- a shard works in ``RUN_DIR/shards/shard_K`` (its checkpoint and summary) and
  logs TensorBoard straight to ``RUN_DIR/tb/trial_XX``;
- when every shard has finished, their trial directories move up into RUN_DIR
  and one ``summary.json`` covers all trials: the run directory is laid out as
  with ``workers=1``;
- while shards run, ``RUN_DIR/checkpoint.pt`` is the run's manifest (config,
  shards, wall time), so ``resume=RUN_DIR`` finds the config and continues
  every shard from its own checkpoint;
- a shard whose parent dies (SIGKILL) exits at once instead of running on,
  orphaned, beside a resumed run.

Results equal those of ``workers=1`` up to the last bits of batched sums
(``tests/test_parallel.py``): on two cores the run takes about half as long.
"""

from __future__ import annotations

import multiprocessing
import os
import pickle
import queue
import shutil
import threading
import time
import traceback
from pathlib import Path

from omegaconf import OmegaConf

from ..errors import ConfigError, InputError, config_context
from .checkpoint import CHECKPOINT, VERSION, CheckpointError, atomic_save, read_checkpoint
from .factories import BUILTIN_LEARNERS, BUILTIN_POLICIES, LEARNERS, POLICIES, register_learner, register_policy
from .kinds import runner_class
from .outputs import AGGREGATES, container, read_summary, summarize, tensorboard_writers, write_summary

SHARDS = "shards"
MANIFEST_EVERY_S = 10.0   # how often a running sharded run updates its manifest's wall time


def usable_cores() -> int:
    """Cores this process may run on (its CPU affinity, e.g. a SLURM allocation), else all of them."""
    try:
        return len(os.sched_getaffinity(0))
    except AttributeError:   # not on Linux
        return os.cpu_count() or 1


def resolve_workers(cfg, value=None) -> int:
    """The number of worker processes for ``cfg``: ``value`` or else ``cfg.workers`` (an integer, or
    auto: one per usable core), at most one per trial; 1 for runners that keep their trials in one process."""
    value = cfg.get("workers", 1) if value is None else value
    shardable = runner_class(cfg).shardable
    if value in (None, "auto"):
        return min(int(cfg.trials), usable_cores()) if shardable else 1
    try:
        n = int(value)
    except (TypeError, ValueError):
        raise ConfigError(f"workers={value!r}: give a number of processes (1, 2, ...) or auto") from None
    if n < 1:
        raise ConfigError(f"workers={value!r}: need at least 1")
    if n > 1 and not shardable:
        raise ConfigError(f"workers={n}: exp={cfg.exp.name!r} with learner={cfg.learner.name!r} runs its trials "
                          f"in one process; use workers=1")
    return min(n, int(cfg.trials))


def shard_indices(n_trials: int, n_shards: int) -> list[list[int]]:
    """Trial indices 0..n_trials-1 in n_shards contiguous shards whose sizes differ by at most one."""
    if not 1 <= n_shards <= n_trials:
        raise InputError(f"cannot split {n_trials} trials into {n_shards} shards")
    size, extra = divmod(n_trials, n_shards)
    shards, start = [], 0
    for k in range(n_shards):
        stop = start + size + (k < extra)
        shards.append(list(range(start, stop)))
        start = stop
    return shards


def shard_dir(run_dir: Path, shard: int) -> Path:
    return Path(run_dir) / SHARDS / f"shard_{shard}"


# --------------------------------------------------------------------------- manifest
def write_manifest(run_dir: Path, cfg, shards: list[list[int]], wall_time_s: float = 0.0,
                   finished: bool = False) -> None:
    """RUN_DIR/checkpoint.pt of a sharded run: what ``resume`` needs to find the shards."""
    Path(run_dir).mkdir(parents=True, exist_ok=True)
    atomic_save({"version": VERSION, "config": cfg if isinstance(cfg, dict) else container(cfg),
                 "shards": shards, "wall_time_s": wall_time_s, "finished": finished}, Path(run_dir) / CHECKPOINT)


def read_manifest(run_dir: Path) -> dict | None:
    """The manifest in ``run_dir``, or None when its checkpoint is a one-process runner's."""
    state = read_checkpoint(Path(run_dir) / CHECKPOINT)
    return state if "shards" in state else None


# --------------------------------------------------------------------------- one shard
class SharedCount:
    """The runner's progress hook inside a worker: adds finished roll-outs to a count the parent reads."""

    def __init__(self, value):
        self.value = value

    def update(self, n: int = 1) -> None:
        with self.value.get_lock():
            self.value.value += n


def run_shard(cfg, run_dir, shard: int, indices: list[int], resume: bool = False, progress=None) -> dict:
    """Trials ``indices`` of ``cfg`` (a config or its dict) in this process, in RUN_DIR/shards/shard_K.

    With ``resume`` it continues the shard's checkpoint, if the shard got as far
    as one. Returns the shard's summary.
    """
    cfg = OmegaConf.create(cfg) if isinstance(cfg, dict) else cfg
    out = shard_dir(run_dir, shard)
    with config_context(f"setting up exp={cfg.exp.name!r}"):   # a subclass's own checks of its config
        runner = runner_class(cfg)(cfg, out, writer_factory=tensorboard_writers(run_dir), trial_indices=indices)
    try:
        return runner.run(progress=progress, resume=resume and (out / CHECKPOINT).exists())
    finally:
        runner.close()


def merge_shards(run_dir: Path, cfg, shards: list[list[int]], summaries: list[dict], wall: float) -> dict:
    """Move the finished shards' trial directories into RUN_DIR and write one summary.json over them all."""
    run_dir = Path(run_dir)
    for k, indices in enumerate(shards):
        for i in indices:
            src, dst = shard_dir(run_dir, k) / f"trial_{i:02d}", run_dir / f"trial_{i:02d}"
            if src.exists():        # else moved already, by a session killed while merging
                if dst.exists():
                    shutil.rmtree(dst)
                os.replace(src, dst)
    scene = shard_dir(run_dir, 0) / "scene.json"
    if scene.exists():
        os.replace(scene, run_dir / "scene.json")
    trials = [entry for s in summaries for entry in s["trials"]]   # shards are contiguous, in order
    meta = {k: v for k, v in summaries[0].items() if k != "trials" and k not in AGGREGATES}
    summary = summarize(meta, trials, wall)
    write_summary(run_dir, summary)
    write_manifest(run_dir, cfg, shards, wall, finished=True)
    shutil.rmtree(run_dir / SHARDS, ignore_errors=True)
    return summary


# --------------------------------------------------------------------------- worker processes
def _exit_with_parent() -> None:
    """Watchdog thread of a worker: exit as soon as the parent process is gone (its sentinel fires)."""
    from multiprocessing.connection import wait

    parent = multiprocessing.parent_process()
    if parent is not None:
        wait([parent.sentinel])
        os._exit(3)   # like the SIGKILL the parent got: the last checkpoint stands


def plugins(cfg) -> dict:
    """The run's registered (not built-in) policy and learner builders, to register again in each worker.

    Workers are fresh interpreters: what this process registered must travel to them, so a builder that
    cannot be pickled (a lambda, a local function) is a ConfigError before any worker starts.
    """
    out = {}
    for key, table, builtin in (("policy", POLICIES, BUILTIN_POLICIES), ("learner", LEARNERS, BUILTIN_LEARNERS)):
        name = cfg[key].get("name")
        if name in table and name not in builtin:
            try:
                pickle.dumps(table[name])
            except Exception as e:  # noqa: BLE001 - lambdas, local functions, closures over unpicklable state
                raise ConfigError(f"workers>1: {key}.name={name!r} was registered with a builder the worker "
                                  f"processes cannot receive ({type(e).__name__}: {e}); register a module-level "
                                  f"function instead, or run with workers=1") from None
            out[key] = (name, table[name])
    return out


def _worker(cfg: dict, run_dir: str, shard: int, indices: list[int], resume: bool, count, results,
            registered: dict) -> None:
    threading.Thread(target=_exit_with_parent, daemon=True).start()
    try:
        for key, (name, builder) in registered.items():
            (register_policy if key == "policy" else register_learner)(name, builder)
        results.put(("done", shard, run_shard(cfg, run_dir, shard, indices, resume, SharedCount(count))))
    except BaseException as e:  # noqa: BLE001 - every failure goes back to the parent
        try:
            pickle.dumps(e)
        except Exception:  # noqa: BLE001 - an exception that cannot travel: send its text
            e = RuntimeError(f"shard {shard}: {type(e).__name__}: {e}\n{traceback.format_exc()}")
        results.put(("error", shard, e))


def run_sharded(cfg, run_dir, workers: int | None, resume: bool = False, progress=None) -> dict:
    """Run ``cfg``'s trials in ``workers`` processes into ``run_dir``; returns the summary.

    ``resume``: continue the run's shards, as many as it started with (``workers`` is not used).

    ``progress``: a tqdm bar, advanced by the roll-outs all shards finish.
    """
    run_dir = Path(run_dir)
    config = container(cfg)
    if resume:
        manifest = read_manifest(run_dir)
        if manifest is None:
            raise CheckpointError(f"resume: {run_dir} holds a one-process run's checkpoint, not shards")
        if manifest["finished"]:
            return read_summary(run_dir)
        shards, wall_before = manifest["shards"], float(manifest["wall_time_s"])
    else:
        if workers is None:
            raise InputError("run_sharded: a new run needs workers, the number of processes")
        shards, wall_before = shard_indices(int(cfg.trials), workers), 0.0
        write_manifest(run_dir, config, shards)
    start = time.perf_counter()
    registered = plugins(cfg)
    ctx = multiprocessing.get_context("spawn")   # a fresh interpreter: no forked torch/pybullet state
    count, results = ctx.Value("q", 0), ctx.Queue()
    procs = [ctx.Process(target=_worker, args=(config, str(run_dir), k, idx, resume, count, results, registered),
                         name=f"stess-shard-{k}") for k, idx in enumerate(shards)]
    for p in procs:
        p.start()
    summaries: dict[int, dict] = {}
    saved = time.perf_counter()
    try:
        while len(summaries) < len(shards):
            try:
                kind, k, value = results.get(timeout=0.5)
            except queue.Empty:
                dead = [p for p in procs if p.exitcode not in (None, 0)]
                if dead and results.empty():
                    raise RuntimeError(f"worker {dead[0].name} died with exit code {dead[0].exitcode}") from None
            else:
                if kind == "error":
                    raise value
                summaries[k] = value
            if progress is not None:
                progress.update(count.value - progress.n)
            if time.perf_counter() - saved > MANIFEST_EVERY_S:
                write_manifest(run_dir, config, shards, wall_before + time.perf_counter() - start)
                saved = time.perf_counter()
    finally:
        for p in procs:   # on an error the other shards stop too; their checkpoints stand
            if p.is_alive() and len(summaries) < len(shards):
                p.terminate()
            p.join()
    wall = wall_before + time.perf_counter() - start
    return merge_shards(run_dir, config, shards, [summaries[k] for k in range(len(shards))], wall)
