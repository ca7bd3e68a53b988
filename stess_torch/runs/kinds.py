"""Experiment kinds: ``exp.kind`` -> how to build its setup, how to score its roll-outs, which runner runs it.

The one place where the run machinery names the paper's experiments. They are
registered by ``"module:attribute"`` and imported on first use, so that the
machinery imports none of them at import time and an experiment module may
subclass :class:`~stess_torch.runs.runner.TrialRunner` without a cycle. A new
kind registers itself the same way (or with the objects)::

    from stess_torch.runs import register_kind
    register_kind("mine", build=build_mine, score=score_mine)   # runs with the plain TrialRunner

and ``exp.kind: mine`` then runs through ``stess-train`` like the paper's kinds.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from dataclasses import dataclass
from importlib import import_module
from pathlib import Path
from typing import Any, Protocol

from ..errors import ConfigError

__all__ = ["DEFAULT_KIND", "ExperimentKind", "SetupBuilder", "Scorer", "Runner", "RunnerClass", "KINDS",
           "register_kind", "experiment_kind", "runner_class"]

# (exp config, robot on the CPU, solver spec {"backend": ..., **options}, damping λ) -> the setup a roll-out needs:
# robot, scene, q0, hierarchy with its policy slot, kernel layout (experiments/reach.py's ReachSetup).
SetupBuilder = Callable[..., Any]
# (setup, exp config, roll-out batch) -> (d (B,), Q (B,T), R (B,), success (B,) bool); differentiable in the batch.
Scorer = Callable[..., tuple]
Ref = str | Callable | type   # an object, or "module:attribute" imported when first asked for


class Runner(Protocol):
    """What ``run.py`` and ``parallel.py`` drive of a kind's runner (``runner.TrialRunner``, its subclasses)."""

    observers: list[Callable[..., None]]   # called after every lockstep iteration (the live viewer)
    reported: bool                         # run() wrote config.yaml and returns.png itself

    def run(self, progress: Any = None, resume: bool = False) -> dict[str, Any]: ...

    def close(self) -> None: ...


class RunnerClass(Protocol):
    """A kind's runner class: named here by protocol, as ``runner.py`` imports this module."""

    shardable: bool   # its trials may run in separate processes (parallel.py)

    def __call__(self, cfg: Any, out_dir: Path, writer_factory: Callable[..., Any] | None = None, *,
                 trial_indices: Sequence[int] | None = None) -> Runner: ...

DEFAULT_KIND = "reach"   # what a config without exp.kind runs (the reach experiments, Exp 1-3)
_RUNNER = "stess_torch.runs.runner:TrialRunner"


@dataclass(frozen=True)
class ExperimentKind:
    """What the runner needs of a kind of experiment: its setup builder, its score and its runner class."""

    build: SetupBuilder
    score: Scorer
    runner: RunnerClass


KINDS: dict[str, tuple[Ref, Ref, Ref]] = {
    "reach": ("stess_torch.experiments.reach:build_reach", "stess_torch.experiments.reach:reach_score", _RUNNER),
    "grasp": ("stess_torch.experiments.grasp:build_grasp", "stess_torch.experiments.grasp:grasp_score",
              "stess_torch.experiments.grasp:GraspRunner"),
    "reach_global": ("stess_torch.experiments.reach:build_reach", "stess_torch.experiments.reach:reach_score",
                     "stess_torch.experiments.global_reach:GlobalReachRunner"),
}


def _resolve(ref: Ref) -> Any:
    if not isinstance(ref, str):
        return ref
    module, _, name = ref.partition(":")
    return getattr(import_module(module), name)


def register_kind(name: str, build: SetupBuilder | str, score: Scorer | str, runner: type | str = _RUNNER) -> None:
    """Make ``exp.kind: NAME`` run ``build``'s setup, scored by ``score``, with ``runner`` (a TrialRunner)."""
    KINDS[name] = (build, score, runner)


def experiment_kind(name: str | None) -> ExperimentKind:
    """The registered kind ``name`` (its modules imported now); a ConfigError listing the known ones."""
    if name not in KINDS:
        raise ConfigError(f"exp.kind {name!r} has no runner; available: {sorted(KINDS)}")
    return ExperimentKind(*(_resolve(ref) for ref in KINDS[name]))


def runner_class(cfg: Any) -> RunnerClass:
    """The runner for ``exp.kind``; every learner runs through it (the learner is a plug-in, not a kind)."""
    return experiment_kind(cfg.exp.get("kind")).runner
