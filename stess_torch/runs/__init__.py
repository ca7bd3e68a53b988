"""The run machinery: trials, processes, checkpoints, run directories, reports; any experiment kind.

What to run comes from ``kinds.py``, the one registry of experiment kinds
(``exp.kind`` -> setup builder, score, runner class); the paper's experiments
(``stess_torch.experiments``) are imported from there when a run first asks
for them. The rest knows no experiment:

- ``config.py``: the one config loader (``compose_config``, ``load_exp``);
- ``factories.py``: robot, policy and learner from their config groups (``register_learner``,
  ``register_policy``);
- ``runner.py``: :class:`TrialRunner`, one lockstep protocol for every learner; ``checks.py``: its setup checks;
- ``trial.py``, ``checkpoint.py``, ``outputs.py``: a trial's state, its checkpoints, the run directory;
- ``parallel.py``: a ``workers=N`` run split over processes; ``run.py``: :func:`run_experiment`;
- ``devices.py``: the configured device; ``report.py``: tables and return curves.
"""

from .config import compose_config, load_exp
from .factories import register_learner, register_policy
from .kinds import ExperimentKind, experiment_kind, register_kind, runner_class
from .run import run_experiment
from .runner import ReachRunner, TrialRunner

__all__ = ["compose_config", "load_exp", "register_learner", "register_policy", "ExperimentKind", "experiment_kind",
           "register_kind", "runner_class", "run_experiment", "TrialRunner", "ReachRunner"]
