"""The paper's experiments: reach (Exp 1-3, ``reach.py``), grasp (``grasp.py`` and its grasp phase,
``grasping.py``), global reach (``global_reach.py``), their typed specs (``specs.py``), rewards
(``reward.py``, eq. 8 and 9) and the batched roll-out they share (``rollout.py``).

They are run by the run machinery (``stess_torch.runs``), which finds them per ``exp.kind``
through its registry (``runs/kinds.py``). Its entry points are importable from here too
(``from stess_torch.experiments import run_experiment, compose_config``): resolved on first use,
since the machinery imports ``rollout`` from this package.
"""

from __future__ import annotations

from typing import Any

# The run machinery's public names, from stess_torch.runs.
_FROM_RUNS = ("compose_config", "load_exp", "register_learner", "register_policy", "ExperimentKind", "experiment_kind",
              "register_kind", "runner_class", "run_experiment", "TrialRunner", "ReachRunner")

__all__ = list(_FROM_RUNS)


def __getattr__(name: str) -> Any:
    if name in _FROM_RUNS:
        from .. import runs

        return getattr(runs, name)
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")
