"""Kinematics from a compiled chain's frames: the Jacobian basis and sphere centres in NumPy.

``CompiledKinematics`` is a :class:`~stess_torch.robot.kinematics.Kinematics` whose (F,B,4,4)
frames come from a chain object with ``frames(q)`` (a ``PinocchioChain`` of
pinocchio_chain.py, or our C++ ``CompiledChain`` of compiled_chain.py) and whose
Jacobian basis and sphere centres are built in NumPy, without torch's per-op overhead:
every task sees the same interface and gets torch tensors. It has no gradients, runs on
the CPU and in float64 only; ``Robot.kinematics`` decides when it is used, and with which
chain (``Robot.use_kinematics``).
"""

from __future__ import annotations

from typing import TYPE_CHECKING, Protocol

import numpy as np
import torch

from .torch_kinematics import Kinematics

if TYPE_CHECKING:
    from .tables import ChainTables

__all__ = ["CompiledKinematics", "FramesSource"]


class FramesSource(Protocol):
    """A compiled chain: ``PinocchioChain``, ``CompiledChain``."""

    def frames(self, q: np.ndarray) -> np.ndarray:
        """(F,B,4,4) world frames of every chain link, pytorch-kinematics' frame order, at q (B,n) float64."""


def _cross_cols(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Cross products along axis 1 of (B,3,n) arrays (np.cross's wrapper costs more than this)."""
    a0, a1, a2 = a[:, 0], a[:, 1], a[:, 2]
    b0, b1, b2 = b[:, 0], b[:, 1], b[:, 2]
    return np.stack((a1 * b2 - a2 * b1, a2 * b0 - a0 * b2, a0 * b1 - a1 * b0), axis=1)


class CompiledKinematics(Kinematics):
    """:class:`Kinematics` from a compiled chain's frames, its Jacobian basis and sphere centres in NumPy.

    ``chain``: a ``PinocchioChain`` or a ``CompiledChain``, anything whose ``frames(q)`` gives the
    (F,B,4,4) world frames at q (B,n) in pytorch-kinematics' frame order. Same outputs as the
    pytorch-kinematics path (to rounding), no autograd graph.
    """

    def __init__(self, tables: ChainTables, q: torch.Tensor, batched: bool, chain: FramesSource,
                 compiled_rows: bool = False) -> None:
        frames = chain.frames(q.detach().numpy())
        self._frames_np = frames   # the C++ rows read these (Kinematics.compiled_rows)
        super().__init__(tables, q, torch.from_numpy(frames), batched, compiled_rows)

    def _jacobian_basis(self) -> torch.Tensor:
        if self._basis is None:
            t = self.tables
            T = self._frames_np[t.dof_frames_np]                   # (n,B,4,4) joint frames
            B = T.shape[1]
            if t.axis_column is not None:
                zT = T[..., :3, t.axis_column].transpose(1, 2, 0)   # (B,3,n) world axes
                if t.axis_sign is not None:
                    zT = zT * t.axis_sign_np
            else:
                zT = np.einsum("nbij,nj->bin", T[..., :3, :3], t.dof_axes_np)
            oT = T[..., :3, 3].transpose(1, 2, 0)                    # (B,3,n) world joint origins
            zxe = zT[:, t.cross_index_np] * t.cross_sign_np       # (B,9,n): rows (l,i) of z_j x e_l
            w = _cross_cols(oT, zT)                                  # o_j x z_j
            if not t.all_revolute:
                rev = t.dof_revolute_np
                zxe = zxe * rev
                w = np.where(rev, w, zT)
            self._basis = torch.from_numpy(np.concatenate([zxe, w], axis=1).reshape(B, 4, -1))
        return self._basis

    def _sphere_centers_h(self) -> torch.Tensor:
        if self._centers is None:
            t = self.tables
            t.require_spheres()
            T = self._frames_np[t.sphere_frames_np]                 # (S,B,4,4)
            # each sphere's centre in every batch element: the same sums as np.matmul's of (S,B,4,4) @
            # (S,1,4,1), bit for bit, ~2.5x faster at B = 1024 (matmul loops over 4x4 matrices one by one)
            c = np.einsum("sbij,sj->bsi", T, t.sphere_local_np.reshape(len(T), 4))   # (B,S,4)
            self._centers = torch.from_numpy(c)
        return self._centers
