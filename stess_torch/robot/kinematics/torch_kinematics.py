"""Kinematics: every link frame of one batched FK pass, and the point/axis Jacobians assembled from them."""

from __future__ import annotations

from collections.abc import Sequence
from functools import cached_property
from types import ModuleType
from typing import TYPE_CHECKING, Literal, overload

import numpy as np
import torch

from ..._extensions import load_extension
from ...errors import InputError

if TYPE_CHECKING:
    from .tables import ChainTables

__all__ = ["Kinematics", "ROWS_EXTENSION", "rows_extension"]

ROWS_EXTENSION = f"{__package__}._clearance"   # the C++ rows (_clearance.cpp): points, axes, SphereClearance's


# A link-frame point or direction: (3,) or (B,3), a tensor or a sequence of floats.
Vector = torch.Tensor | Sequence[float] | Sequence[Sequence[float]]


def rows_extension(who: str) -> ModuleType:
    """The C++ rows module; ``InputError`` "``who``: compiled_rows=True needs the C++ extension ..." saying how
    to build it where it is not built."""
    return load_extension(ROWS_EXTENSION, f"{who}: compiled_rows=True")


class Kinematics:
    """All link frames of one batched FK pass at ``q``, and Jacobians assembled from them.

    Outputs have a leading batch dimension B; when ``robot.kinematics`` got an
    unbatched ``q`` (n,), every output is unbatched too. Points and axes are given
    in the link's own frame; results are in the world (chain root) frame. Results
    may share memory with cached intermediates: do not modify them in place.

    ``tables``: the chain's q-independent tables (``robot.tables``); ``frames``: (F,B,4,4) every
    link frame at q (B,n), pytorch-kinematics' frame order.

    ``compiled_rows``: whether the points, axes and their Jacobians here, and the tasks
    that have C++ rows (``SphereClearance``), are computed in C++ (_clearance.cpp)
    from the frames: where the robot asks for it (``Robot.use_kinematics(...,
    compiled_rows=True)``: the argument) and the frames are CPU float64 with no gradient to carry
    (they do not require grad, or grad mode is off). Equal to the torch results to
    rounding, not bit for bit, and without an autograd graph; otherwise the torch path.
    """

    def __init__(self, tables: ChainTables, q: torch.Tensor, frames: torch.Tensor, batched: bool,
                 compiled_rows: bool = False) -> None:
        self.tables = tables
        self.q = q if batched else q[0]
        self._frames = frames            # (F,B,4,4), pytorch-kinematics frame order
        self._batched = batched
        self.compiled_rows = compiled_rows and frames.dtype is torch.float64 and \
            frames.device.type == "cpu" and not (frames.requires_grad and torch.is_grad_enabled())
        self._basis: torch.Tensor | None = None     # (B,4,3n) Jacobian basis, built on first Jacobian
        self._centers: torch.Tensor | None = None   # (B,S,4) homogeneous sphere centres, built on first use
        # ee_position(), ee_jacobian(): built on first use (a step asks for the position twice: the
        # movement task and the policy's state)
        self._ee: torch.Tensor | None = None
        self._ee_jac: torch.Tensor | None = None

    # ---- helpers -------------------------------------------------------------------------

    def _out(self, t: torch.Tensor) -> torch.Tensor:
        return t if self._batched else t[0]

    def _local(self, value: Vector | None, name: str, w: float) -> torch.Tensor | None:
        """A link-frame point (w=1) or direction (w=0) as (3,), (1,3) or (B,3) in the robot's dtype/device,
        its shape checked; None for the default point (the link's origin)."""
        t = self.tables
        if value is None:
            if w == 1.0:
                return None
            raise InputError(f"{name} is required")
        v = torch.as_tensor(value, dtype=t.dtype, device=t.device)
        B = self._frames.shape[1]
        if not (v.shape == (3,) or (v.ndim == 2 and v.shape[-1] == 3 and v.shape[0] in (1, B))):
            expected = f"(3,) or ({B}, 3)" if self._batched else "(3,)"
            raise InputError(f"{name}: expected shape {expected}, got shape {tuple(v.shape)}")
        return v

    def _homogeneous(self, value: Vector | None, name: str, w: float) -> torch.Tensor:
        """A link-frame point (w=1) or direction (w=0) as (4,) or (B,4) in the robot's dtype/device."""
        v = self._local(value, name, w)
        if v is None:
            return self.tables.origin_h
        return torch.cat([v, v.new_full(v.shape[:-1] + (1,), w)], dim=-1)

    # ---- the C++ path (compiled_rows) ------------------------------------------------------

    @cached_property
    def _frames_np(self) -> np.ndarray:
        """(F,B,4,4) the frames as a C-contiguous float64 array: a view of them (CompiledKinematics sets it)."""
        return np.ascontiguousarray(self._frames.detach().numpy())

    def _compiled_local(self, value: Vector | None, name: str, w: float) -> np.ndarray | None:
        """``value`` checked as ``_homogeneous`` checks it, as (1,3) or (B,3) for the C++ call; None where a
        gradient must reach it (it requires grad, grad mode on): then the torch path takes the call."""
        v = self._local(value, name, w)
        if v is None:
            return self.tables.origin_np
        if v.requires_grad and torch.is_grad_enabled():
            return None
        return np.ascontiguousarray(v.detach().numpy()).reshape(-1, 3)

    @overload
    def _compiled_point(self, who: str, f: int, local: np.ndarray, w: float,
                        jacobian: Literal[True]) -> tuple[torch.Tensor, torch.Tensor]: ...

    @overload
    def _compiled_point(self, who: str, f: int, local: np.ndarray, w: float,
                        jacobian: Literal[False]) -> tuple[torch.Tensor, None]: ...

    def _compiled_point(self, who: str, f: int, local: np.ndarray, w: float,
                        jacobian: bool) -> tuple[torch.Tensor, torch.Tensor | None]:
        """(x (B,3), J (B,3,n), None without ``jacobian``) of the vector [local; w] fixed in frame f, from
        _clearance.cpp."""
        t = self.tables
        try:
            x, J = rows_extension(who).point(self._frames_np, f, local, w, jacobian, t.dof_frames_np,
                                              t.dof_axes_np, t.dof_revolute_np, t.ancestors_np)
        except ValueError as err:   # the robot's arrays: the C++ names the argument
            raise InputError(f"{who}, compiled_rows=True: {err}") from None
        return self._out(torch.from_numpy(x)), None if J is None else self._out(torch.from_numpy(J))

    def _apply(self, f: int, v_h: torch.Tensor) -> torch.Tensor:
        """(B,4) frame f applied to a homogeneous (4,) or (B,4) vector."""
        T = self._frames[f]                                    # (B,4,4)
        return (T @ v_h.unsqueeze(-1)).squeeze(-1) if v_h.ndim == 2 else T @ v_h

    def _jacobian_basis(self) -> torch.Tensor:
        """(B,4,3n) matrix M with  [x; w] @ M = Jacobian columns (3,n) of a homogeneous point/direction.

        Column j of a point p is z_j x p + o_j x z_j (= z_j x (p - o_j)) for a revolute
        joint and z_j for a prismatic one; z_j x p = sum_l p_l (z_j x e_l) is linear in p,
        so one (B,P,4) @ (B,4,3n) product gives the Jacobians of P points at once.
        """
        if self._basis is None:
            t = self.tables
            F = self._frames
            B = F.shape[1]
            if t.dof_run is not None and t.axis_column is not None:
                # The views below (frames[run][..., :3, k].permute(1, 2, 0)) as one as_strided each:
                # the same elements with the same strides, two ops instead of seven.
                (f0, f1), (sF, sB, sR, sC) = t.dof_run, F.stride()
                off = F.storage_offset() + f0 * sF
                zT = F.as_strided((B, 3, f1 - f0), (sB, sR, sF), off + t.axis_column * sC)   # (B,3,n) world axes
                if t.axis_sign is not None:
                    zT = zT * t.axis_sign
                oT = F.as_strided((B, 3, f1 - f0), (sB, sR, sF), off + 3 * sC)   # (B,3,n) world joint origins
            else:
                T = t.select(F, t.dof_frames, t.dof_run)   # (n,B,4,4) joint frames
                if t.axis_column is not None:                     # every axis is +-e_k: a column of R
                    zT = T[..., :3, t.axis_column].permute(1, 2, 0)  # (B,3,n) world axes
                    if t.axis_sign is not None:
                        zT = zT * t.axis_sign
                else:
                    zT = torch.einsum("nbij,nj->bin", T[..., :3, :3], t.dof_axes)
                oT = T[..., :3, 3].permute(1, 2, 0)                 # (B,3,n) world joint origins
            zxe = zT.index_select(1, t.cross_index) * t.cross_sign   # (B,9,n): rows (l,i) of z_j x e_l
            w = torch.linalg.cross(oT, zT, dim=1)               # (B,3,n): o_j x z_j
            if not t.all_revolute:
                zxe = zxe * t.dof_revolute_f
                w = torch.where(t.dof_revolute, w, zT)
            self._basis = torch.cat([zxe, w], dim=1).view(B, 4, -1)
        return self._basis

    def _columns(self, v_h: torch.Tensor, mask: torch.Tensor) -> torch.Tensor:
        """Jacobians (B,P,3,n) of homogeneous world vectors v_h (B,P,4); mask (P*3*n,) keeps ancestors."""
        B, P = v_h.shape[:2]
        J = v_h @ self._jacobian_basis()                       # (B,P,3n), fresh: safe to mask in place
        # mask on the flat layout: broadcasting over small inner dims is several times slower
        J.view(B, -1).mul_(mask)
        return J.view(B, P, 3, self.tables.n_dof)

    # ---- frames and points ---------------------------------------------------------------

    def transform(self, link: str) -> torch.Tensor:
        """(B,4,4) pose of ``link``'s frame in the world frame."""
        return self._out(self._frames[self.tables.frame(link)])

    def position(self, link: str, point: Vector | None = None) -> torch.Tensor:
        """(B,3) world position of ``point`` (3,) or (B,3), given in ``link``'s frame (default: its origin)."""
        f = self.tables.frame(link)
        if self.compiled_rows and (local := self._compiled_local(point, "point", 1.0)) is not None:
            return self._compiled_point("position", f, local, 1.0, False)[0]
        p = self._apply(f, self._homogeneous(point, "point", 1.0))
        return self._out(p[..., :3])

    def point_jacobian(self, link: str, point: Vector | None = None) -> torch.Tensor:
        """(B,3,n) d p_world / dq of ``point`` fixed in ``link``'s frame (default: its origin)."""
        f = self.tables.frame(link)
        if self.compiled_rows and (local := self._compiled_local(point, "point", 1.0)) is not None:
            return self._compiled_point("point_jacobian", f, local, 1.0, True)[1]
        return self._out(self._point_jacobian(f, self._homogeneous(point, "point", 1.0)))

    def _point_jacobian(self, f: int, point_h: torch.Tensor) -> torch.Tensor:
        p = self._apply(f, point_h)                            # (B,4), last entry 1
        return self._columns(p.unsqueeze(1), self.tables.ancestors_flat[f])[:, 0]

    def axis(self, link: str, axis_local: Vector) -> torch.Tensor:
        """(B,3) world direction of the link-fixed vector ``axis_local`` (3,) or (B,3)."""
        f = self.tables.frame(link)
        if self.compiled_rows and (local := self._compiled_local(axis_local, "axis_local", 0.0)) is not None:
            return self._compiled_point("axis", f, local, 0.0, False)[0]
        a = self._apply(f, self._homogeneous(axis_local, "axis_local", 0.0))
        return self._out(a[..., :3])

    def axis_jacobian(self, link: str, axis_local: Vector) -> torch.Tensor:
        """(B,3,n) d axis_world / dq: column j is ``z_j x a_world`` for revolute ancestors j, else 0."""
        f = self.tables.frame(link)
        if self.compiled_rows and (local := self._compiled_local(axis_local, "axis_local", 0.0)) is not None:
            return self._compiled_point("axis_jacobian", f, local, 0.0, True)[1]
        a = self._apply(f, self._homogeneous(axis_local, "axis_local", 0.0))   # (B,4), last entry 0
        return self._out(self._columns(a.unsqueeze(1), self.tables.ancestors_flat[f])[:, 0])

    # ---- collision spheres and end effector ----------------------------------------------

    def _sphere_centers_h(self) -> torch.Tensor:
        if self._centers is None:
            t = self.tables
            t.require_spheres()
            T = t.select(self._frames, t.sphere_frames, None)  # (S,B,4,4)
            S, B = T.shape[:2]
            # S matrix-vector products over B*4 rows each; the result is a (B,S,4) view
            self._centers = torch.bmm(T.view(S, B * 4, 4), t.sphere_local_h).view(S, B, 4).transpose(0, 1)
        return self._centers

    def sphere_centers(self) -> torch.Tensor:
        """(B,S,3) world centres of ``robot.collision_spheres``, in that order."""
        return self._out(self._sphere_centers_h()[..., :3])

    def sphere_jacobians(self, index: torch.Tensor | None = None) -> torch.Tensor:
        """(B,S,3,n) point Jacobians of all collision-sphere centres at once; with ``index``
        (B,K) of sphere numbers (K,) unbatched, only those: (B,K,3,n), in that order.

        A task that keeps its K closest spheres asks for those only (the clearance keeps 8
        of YuMi's 21): the columns cost one small product per sphere.
        """
        if index is None:
            return self._out(self._columns(self._sphere_centers_h(), self.tables.sphere_mask_flat))
        t = self.tables
        c = self._sphere_centers_h()                           # (B,S,4)
        B, S = c.shape[:2]
        idx = index if isinstance(index, torch.Tensor) and index.device == c.device else \
            torch.as_tensor(index, device=c.device)
        if idx.dtype not in (torch.int64, torch.int32) or idx.ndim not in (1, 2):
            raise InputError(f"sphere_jacobians: index must be an integer tensor (B,K) or (K,), "
                             f"got {idx.dtype} of shape {tuple(idx.shape)}")
        if idx.ndim == 1:
            idx = idx.expand(B, -1)
        if idx.shape[0] != B:
            raise InputError(f"sphere_jacobians: index has {idx.shape[0]} rows, the kinematics B={B}")
        K, n = idx.shape[1], t.n_dof
        try:   # gather checks the range itself: no extra pass over idx on the hot path
            v = c.gather(1, idx.unsqueeze(-1).expand(-1, -1, 4))   # (B,K,4)
        except RuntimeError:
            raise InputError(f"sphere_jacobians: index out of range [0, {S}): "
                             f"{idx.min().item()}..{idx.max().item()}") from None
        J = v @ self._jacobian_basis()                         # (B,K,3n), fresh
        J.mul_(t.sphere_mask.index_select(0, idx.reshape(-1)).view(B, K, -1))
        return self._out(J.view(B, K, 3, n))

    def ee_position(self) -> torch.Tensor:
        """(B,3) world position of the end-effector point (``ee_link`` + ``tcp_offset``)."""
        if self._ee is not None:
            return self._ee
        if self.compiled_rows:
            return self._compiled_ee()[0]
        t = self.tables
        p = self._out(self._apply(t.ee_frame, t.tcp_h)[..., :3])
        # Kept for the next call unless it carries a graph: there two uses must stay two nodes, or
        # backward would sum their gradients before the product instead of after it (other bits).
        if not p.requires_grad:
            self._ee = p
        return p

    def ee_jacobian(self) -> torch.Tensor:
        """(B,3,n) point Jacobian of the end-effector point."""
        if self._ee_jac is not None:
            return self._ee_jac
        if self.compiled_rows:
            return self._compiled_ee()[1]
        t = self.tables
        J = self._out(self._point_jacobian(t.ee_frame, t.tcp_h))
        if not J.requires_grad:   # as in ee_position
            self._ee_jac = J
        return J

    def _compiled_ee(self) -> tuple[torch.Tensor, torch.Tensor]:
        """ee_position and ee_jacobian from one C++ call, both kept for the step's next asks."""
        t = self.tables
        self._ee, self._ee_jac = self._compiled_point("ee_position", t.ee_frame, t.tcp_np, 1.0, True)
        return self._ee, self._ee_jac
