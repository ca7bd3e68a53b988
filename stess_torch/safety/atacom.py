"""ATACOM (Liu, Tateo, Bou-Ammar & Peters, CoRL 2021): acting on the constraint manifold.

Constraints ``c(q) ≤ 0`` (k rows): each finite bound of a safety task gives one,
c = e_lower − e (J_c = −J) or c = e − e_upper (J_c = J). A slack μ ≥ 0 per row turns them
into equalities on the augmented state (q, μ)::

    F(q, μ) = c(q) + ½ μ² = 0,          J_F = [J_c, diag(μ)]   (k × (n + k))

The slack is read off the configuration, μ = √(max(−2c, 0)), so F = max(c, 0): zero inside
the safe set, the violation outside. With N (n + k × n) an orthonormal basis of the null space
of J_F (the tangent space of the manifold) and α the action's coordinates in it, the
velocity-level control is::

    [q̇; μ̇] = N α − K_c J_F⁺ F

the first term moves along the manifold (ċ = −μ μ̇: a constraint can only be approached as its
slack shrinks, so c stays ≤ 0 to first order), the second pulls a violated constraint back.
The action space stays the env's (ė*, as for every method of the table): α = Nᵀ [q̇_cmd; 0],
the coordinates of the command q̇_cmd (layers.py), so N α = (I − J_F⁺ J_F)[q̇_cmd; 0], whose
q̇ part in closed form is ``q̇_cmd − J_cᵀ M⁻¹ (J_c q̇_cmd + K_c F)``, M = J_c J_cᵀ + diag(μ²) + εI.
q̇ is then scaled down uniformly to the joints' speed limits (a direction-keeping cut).

Guarantee: c ≤ 0 every step to first order in dt (discrete steps overshoot by O(dt²), which the
K_c term removes); no QP, so no infeasibility, but: near a boundary (μ → 0) the tangent space
leaves the arm little speed away from it too (it "sticks" until α moves μ), and where two
active constraints' J_c rows are parallel M is singular (ε keeps the step finite).
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import TYPE_CHECKING

import numpy as np
import torch

from ..errors import InputError
from ..hierarchy.task_hierarchy import TaskHierarchy
from ..tasks import Task
from .layers import CommandLayer, ConstraintRows, LayerStep

if TYPE_CHECKING:
    from ..robot import Kinematics

__all__ = ["Atacom", "inequalities", "slack", "tangent_basis", "atacom_qdot"]


def inequalities(rows: ConstraintRows) -> tuple[torch.Tensor, torch.Tensor]:
    """(c (B,k), J_c (B,k,n)) of every finite bound of ``rows``: c ≤ 0 is the constraint."""
    lo_ok = torch.isfinite(rows.e_lower).all(dim=0)
    hi_ok = torch.isfinite(rows.e_upper).all(dim=0)
    c = torch.cat([(rows.e_lower - rows.e)[:, lo_ok], (rows.e - rows.e_upper)[:, hi_ok]], dim=1)
    J = torch.cat([-rows.A[:, lo_ok], rows.A[:, hi_ok]], dim=1)
    return c, J


def slack(c: torch.Tensor) -> torch.Tensor:
    """μ = √(max(−2c, 0)): the slack that puts (q, μ) on the manifold c + ½μ² = 0 where c ≤ 0."""
    return torch.sqrt((-2.0 * c).clamp_min(0.0))


def tangent_basis(Jc: torch.Tensor, mu: torch.Tensor) -> torch.Tensor:
    """N (B, n+k, n): an orthonormal basis of the null space of J_F = [J_c, diag(μ)] (B,k,n+k).

    At full row rank (any μ > 0 makes it so) the null space has dimension n; where J_F loses rank
    the n directions with the smallest singular values are taken.
    """
    B, k, n = Jc.shape
    JF = torch.cat([Jc, torch.diag_embed(mu)], dim=2)
    _, _, Vh = torch.linalg.svd(JF, full_matrices=True)
    return Vh[:, k:, :].transpose(1, 2)


def atacom_qdot(qdot_cmd: torch.Tensor, c: torch.Tensor, Jc: torch.Tensor, gain: float, eps: float = 1e-8
                ) -> torch.Tensor:
    """q̇ (B,n) of the command q̇_cmd (B,n) in the tangent space, with the error correction
    −K_c J_F⁺ F (module docstring)."""
    mu = slack(c)
    F = c.clamp_min(0.0)   # = c + ½μ²
    M = Jc @ Jc.transpose(1, 2) + torch.diag_embed(mu * mu + eps)
    rhs = (Jc @ qdot_cmd.unsqueeze(2)).squeeze(2) + gain * F
    lam = torch.linalg.solve(M, rhs)
    return qdot_cmd - (Jc.transpose(1, 2) @ lam.unsqueeze(2)).squeeze(2)


class Atacom(CommandLayer):
    """``safety="atacom"``: the command moved onto the constraint manifold's tangent space.

    ``gain``: K_c (1/s) of the error correction; ``qd_max`` (n,): the joints' speed limits.
    info: ``atacom_violation`` (max(c, 0) over the rows, in the rows' units: rad or m).
    """

    def __init__(self, command: TaskHierarchy, tasks: Sequence[Task], qd_max: torch.Tensor,
                 gain: float = 5.0) -> None:
        super().__init__(command, tasks)
        if not np.isfinite(gain) or gain <= 0:
            raise InputError(f"safety_options.gain (ATACOM's K_c) must be a number > 0, got {gain!r}")
        self.gain = float(gain)
        self.qd_max = torch.as_tensor(qd_max, dtype=torch.float64).reshape(1, -1)

    def filter(self, qdot_cmd: torch.Tensor, rows: ConstraintRows, kin: Kinematics) -> LayerStep:
        c, Jc = inequalities(rows)
        qdot = atacom_qdot(qdot_cmd.to(torch.float64), c, Jc, self.gain)
        over = (qdot.abs() / self.qd_max).max(dim=1, keepdim=True).values.clamp_min(1.0)
        qdot = qdot / over
        worst = c.clamp_min(0.0).max(dim=1).values.numpy()
        return LayerStep(qdot.clone(), {}, {"atacom_violation": worst})
