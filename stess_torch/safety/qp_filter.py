"""Single-QP safety filter (OptLayer, Pham et al. 2018; a CBF-QP in velocity form).

Every step, per arm::

    q̇ = argmin ‖q̇ − q̇_cmd‖²   s.t.   lower ≤ A q̇ ≤ upper

q̇_cmd the command (layers.py: the action through the damped pseudo-inverse of the movement
Jacobian), A, lower, upper the rows of the hierarchy's safety tasks (joint limits with their
speed limits, clearance) stacked in ONE QP without priorities. The clearance rows
ḋ ≥ λ(margin − d) are the discrete CBF condition of h = d − margin (class-K function λh).

Guarantee: hard, every step, to first order in dt, wherever the QP is feasible. Failure: when
the rows conflict (a clearance row that pushes a joint past its limit, an arm already deep
inside an obstacle) the QP is infeasible; the step then reports ``filter_infeasible`` and
sends q̇ = 0 (hold still), never a NaN. The hierarchy in that case keeps the higher level
and relaxes the lower one. Solved with DAQP (a dual active-set method) because it certifies
infeasibility; ProxQP returns "max iterations" on an infeasible QP.
"""

from __future__ import annotations

from typing import TYPE_CHECKING

import daqp
import numpy as np
import torch

from ..errors import InputError
from .layers import CommandLayer, ConstraintRows, LayerStep

if TYPE_CHECKING:
    from ..robot import Kinematics

__all__ = ["QPFilter", "filter_qp"]

_INF = 1e30   # DAQP's infinity: a bound at or past it is no bound


def filter_qp(qdot_cmd: np.ndarray, A: np.ndarray, lower: np.ndarray, upper: np.ndarray, tol: float = 1e-7
              ) -> tuple[np.ndarray, np.ndarray]:
    """(q̇ (B,n), infeasible (B,) bool) of the filter for q̇_cmd (B,n), A (B,m,n), bounds (B,m).

    An infeasible arm (DAQP's exit flag, or an answer off a row by more than ``tol``) gets q̇ = 0.
    """
    B, n = qdot_cmd.shape
    if A.shape[:1] != (B,) or A.shape[2] != n or lower.shape != A.shape[:2] or upper.shape != A.shape[:2]:
        raise InputError(f"filter_qp: shapes q̇_cmd {qdot_cmd.shape}, A {A.shape}, lower {lower.shape}, "
                         f"upper {upper.shape} do not match (B,n), (B,m,n), (B,m)")
    if not (np.isfinite(qdot_cmd).all() and np.isfinite(A).all()):
        raise InputError("filter_qp: q̇_cmd and A must be finite")
    H = np.eye(n)
    sense = np.zeros(A.shape[1], dtype=np.int32)
    out = np.zeros((B, n))
    infeasible = np.zeros(B, dtype=bool)
    lo_all, hi_all = np.clip(lower, -_INF, _INF), np.clip(upper, -_INF, _INF)
    for b in range(B):
        C = np.ascontiguousarray(A[b])
        lo, hi = np.ascontiguousarray(lo_all[b]), np.ascontiguousarray(hi_all[b])
        x, _, flag, _ = daqp.solve(H, -np.ascontiguousarray(qdot_cmd[b]), C, hi, lo, sense.copy())
        x = np.asarray(x)
        ok = flag in (1, 2) and np.isfinite(x).all()
        if ok:
            r = C @ x
            scale = 1.0 + np.abs(np.where(np.abs(lo) < _INF, lo, 0.0)).max(initial=0.0)
            ok = bool(((lo - r).max(initial=0.0) <= tol * scale) and ((r - hi).max(initial=0.0) <= tol * scale))
        if ok:
            out[b] = x
        else:
            infeasible[b] = True
    return out, infeasible


class QPFilter(CommandLayer):
    """``safety="qp_filter"``: the command projected onto the safety rows in one QP.

    info: ``filter_infeasible`` (1.0 where the QP had no answer and the arm held still) and
    ``filter_correction`` (‖q̇ − q̇_cmd‖, rad/s: how much the filter changed the command).
    """

    def filter(self, qdot_cmd: torch.Tensor, rows: ConstraintRows, kin: Kinematics) -> LayerStep:
        cmd = qdot_cmd.detach().cpu().numpy().astype(np.float64)
        qdot, infeasible = filter_qp(cmd, rows.A.cpu().numpy(), rows.lower.cpu().numpy(),
                                     rows.upper.cpu().numpy())
        violations = {}
        if infeasible.any():
            violations["qp_filter"] = torch.from_numpy(infeasible.astype(np.float64))
        return LayerStep(torch.from_numpy(qdot), violations,
                         {"filter_infeasible": infeasible.astype(np.float64),
                          "filter_correction": np.linalg.norm(qdot - cmd, axis=1)})
