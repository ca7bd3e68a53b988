"""A run directory's roll-outs as the viewer shows them: every trial's learning, evaluation and collided
roll-outs, and per roll-out the clearance and each level's slack along time (computed once, then kept)."""

from __future__ import annotations

import threading
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np
import torch

from ..robot import Robot
from ..sim.scene import Scene
from .measures import clearance_along

if TYPE_CHECKING:   # annotations only
    from ..hierarchy import TaskHierarchy

LEARNING, EVALUATION, COLLIDED = "learning", "evaluation", "collided"


@dataclass
class TrialData:
    """One trial's logged roll-outs (rollouts.npz) and its kernels (policy.pt)."""

    index: int
    q: np.ndarray                  # (R,T,n) learning roll-outs
    ee: np.ndarray                 # (R,T,3)
    R: np.ndarray                  # (R,)
    collided: np.ndarray           # (R,) bool
    eval_q: np.ndarray             # (E,T,n) noise-free roll-outs of θ
    eval_ee: np.ndarray            # (E,T,3)
    eval_R: np.ndarray             # (E,)
    eval_after: np.ndarray         # (E,) learning roll-outs before each
    kernels: np.ndarray | None = None   # (N,3) world positions of the kernel centres
    weights: np.ndarray | None = None   # their learned weights
    set_policy: Callable[[], None] | None = None   # puts this trial's θ into the hierarchy's movement slot

    def members(self, which: str) -> list[tuple[int, str]]:
        """(index into its arrays, label) of the roll-outs of a set: learning, evaluation or collided."""
        if which == EVALUATION:
            return [(i, f"eval {i} (after {int(k)})") for i, k in enumerate(self.eval_after)]
        if which == COLLIDED:
            return [(int(i), f"roll-out {int(i)} (collided)") for i in np.flatnonzero(self.collided)]
        return [(i, f"roll-out {i}") for i in range(len(self.R))]

    def arrays(self, which: str) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """(q, ee, R) arrays a set's indices point into."""
        return (self.eval_q, self.eval_ee, self.eval_R) if which == EVALUATION else (self.q, self.ee, self.R)

    def sets(self) -> list[str]:
        """The sets this trial has roll-outs in."""
        return [LEARNING] + [s for s, n in ((EVALUATION, len(self.eval_R)), (COLLIDED, int(self.collided.sum())))
                             if n]


def read_trial(path: Path, index: int, robot: Robot) -> TrialData:
    """A trial's rollouts.npz (plain arrays: no pickle); older files without the collision flags or the
    evaluation roll-outs read as having none. Evaluation roll-outs store q only: their hand path is FK."""
    with np.load(path, allow_pickle=False) as z:
        q, ee, R = z["q"], z["ee"], z["R"]
        T, n = q.shape[1:]
        collided = z["collided"] if "collided" in z else np.zeros(len(R), bool)
        eval_q = z["eval_q"] if "eval_q" in z else np.zeros((0, T, n), np.float32)
        eval_R = z["eval_R"] if "eval_R" in z else np.zeros(0)
        eval_after = z["eval_after"] if "eval_after" in z else np.zeros(0, np.int64)
    eval_ee = np.zeros((0, T, 3), np.float32)
    if len(eval_q):
        with torch.no_grad():
            kin = robot.kinematics(torch.as_tensor(eval_q.reshape(-1, n), dtype=torch.float64))
            eval_ee = kin.ee_position().numpy().reshape(len(eval_q), T, 3).astype(np.float32)
    return TrialData(index, q, ee, R, collided.astype(bool), eval_q, eval_ee, eval_R, eval_after)


def level_slacks_along(hierarchy: TaskHierarchy, q: np.ndarray) -> tuple[list[str], np.ndarray]:
    """(level names, (L,T) max |slack| of every level) of ``hierarchy`` at each configuration of q (T,n):
    one batched cascade for the roll-out."""
    with torch.no_grad():
        step = hierarchy.step(torch.as_tensor(np.asarray(q), dtype=torch.float64))
    names = ["+".join(t.name for t in lvl) for lvl in hierarchy.levels]
    rows = [w.abs().reshape(len(q), -1).amax(1).numpy() if w.numel() else np.zeros(len(q))
            for w in step.solution.slacks]
    return names, np.stack(rows)


@dataclass
class Series:
    """Clearance (T,) and slacks (L,T) of roll-outs, computed on first request; shared by every tab."""

    robot: Robot
    scene: Scene
    hierarchy: TaskHierarchy | None
    _cache: dict[tuple[int, str, int], tuple[np.ndarray, list[str], np.ndarray]] = field(default_factory=dict)
    _lock: threading.Lock = field(default_factory=threading.Lock)

    def of(self, trial: TrialData, which: str, i: int) -> tuple[np.ndarray, list[str], np.ndarray]:
        """(clearance (T,), level names, slacks (L,T)) of roll-out i of a trial's set."""
        key = (trial.index, EVALUATION if which == EVALUATION else LEARNING, i)
        with self._lock:   # the hierarchy and its policy slot are one for all tabs
            if key not in self._cache:
                q = trial.arrays(which)[0][i]
                clearance = clearance_along(self.robot, self.scene, q)
                names: list[str] = []
                slacks = np.zeros((0, len(q)))
                if self.hierarchy is not None:
                    if trial.set_policy is not None:
                        trial.set_policy()
                    names, slacks = level_slacks_along(self.hierarchy, q)
                self._cache[key] = (clearance, names, slacks)
            return self._cache[key]
