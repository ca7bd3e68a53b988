"""The chain's frames by Pinocchio for small batches (``robot.kinematics=auto|pinocchio``).

At B = 1 a pytorch-kinematics FK pass is ~60 small tensor ops (~300 µs of per-op
overhead, docs/scale.md); Pinocchio's is a few µs of C++. ``PinocchioChain`` is a
Pinocchio model built from the robot's own pytorch-kinematics chain (same frames,
same float64 offsets, same joint axes), so the two agree to rounding (1e-15 here;
tests/test_kinematics_pinocchio.py holds them to 1e-12 on every known robot). Its
``frames(q)`` feed a ``CompiledKinematics`` (compiled_kinematics.py), as our C++
``CompiledChain``'s do; ``Robot.kinematics`` decides when (``Robot.use_kinematics``).
"""

from __future__ import annotations

import logging
from types import ModuleType
from typing import TYPE_CHECKING, Literal

import numpy as np

from ...errors import InputError

if TYPE_CHECKING:
    from .tables import ChainTables

__all__ = ["PinocchioChain", "pinocchio_available"]

_log = logging.getLogger(__name__)
_pin: ModuleType | Literal[False] | None = None   # the module once imported; False when it is not installed


def _import_pin() -> ModuleType | None:
    """The pinocchio module, or None where it is not installed (tried once)."""
    global _pin
    if _pin is None:
        try:
            import pinocchio
            _pin = pinocchio
        except ImportError as e:
            _log.debug("pinocchio is not installed (%s): kinematics stay on pytorch-kinematics", e)
            _pin = False
    return _pin or None


def pinocchio_available() -> bool:
    """Whether ``import pinocchio`` works (package ``pin``, extra ``fast``)."""
    return _import_pin() is not None


def _joint_model(pin: ModuleType, kind: int, axis: np.ndarray) -> object:
    """Pinocchio's joint for a pytorch-kinematics joint type (1 revolute, 2 prismatic) about ``axis``."""
    unit = {(1, 0): pin.JointModelRX, (1, 1): pin.JointModelRY, (1, 2): pin.JointModelRZ,
            (2, 0): pin.JointModelPX, (2, 1): pin.JointModelPY, (2, 2): pin.JointModelPZ}
    k = int(np.argmax(np.abs(axis)))
    if axis[k] == 1.0 and np.count_nonzero(axis) == 1:   # the usual URDF case: an aligned joint
        return unit[(kind, k)]()
    a = axis / np.linalg.norm(axis)
    return pin.JointModelRevoluteUnaligned(a) if kind == 1 else pin.JointModelPrismaticUnaligned(a)


class PinocchioChain:
    """A Pinocchio model of a robot's chain (its ``tables``): one joint per degree of freedom, one frame per
    chain link.

    pytorch-kinematics computes frame f as ``T[parent] @ offset[f] @ motion_f(q)``; each
    joint here is placed at the product of the fixed offsets since the previous joint,
    and each link's frame at that product in its joint's frame.
    """

    def __init__(self, tables: ChainTables) -> None:
        pin = _import_pin()
        if pin is None:
            raise InputError("kinematics='pinocchio' needs Pinocchio: pip install -e '.[fast]' (package pin)")
        static = tables.offsets_np   # (F,4,4)
        parents = tables.parents_np.tolist()
        kinds = tables.joint_types_np.tolist()
        jidx = tables.joint_index_np.tolist()
        axes = tables.axes_np
        model = pin.Model()
        # frame f -> (pinocchio joint id, placement of f in that joint's frame as 4x4)
        where: list[tuple[int, np.ndarray]] = []
        q_index = np.empty(tables.n_dof, dtype=np.int64)   # our joint j -> its entry of pinocchio's q
        for f in range(len(static)):
            parent_joint, above = (0, np.eye(4)) if parents[f] < 0 else where[parents[f]]
            placement = above @ static[f]
            if kinds[f] == 0:
                where.append((parent_joint, placement))
                continue
            if kinds[f] not in (1, 2):
                raise InputError(f"{tables.name}: joint type {kinds[f]} of link {tables.link_names[f]!r} "
                                 "is neither revolute nor prismatic")
            jid = model.addJoint(parent_joint, _joint_model(pin, kinds[f], axes[jidx[f]]),
                                 pin.SE3(placement[:3, :3].copy(), placement[:3, 3].copy()), f"j{f}")
            q_index[jidx[f]] = model.joints[jid].idx_q
            where.append((jid, np.eye(4)))
        for f, (jid, placement) in enumerate(where):
            model.addFrame(pin.Frame(f"f{f}", jid, pin.SE3(placement[:3, :3].copy(), placement[:3, 3].copy()),
                                     pin.FrameType.OP_FRAME))
        if model.nq != tables.n_dof:
            raise InputError(f"{tables.name}: the Pinocchio model has {model.nq} joint coordinates, "
                             f"the chain {tables.n_dof}")
        self.model = model
        self.data = model.createData()
        self._pin = pin
        self._q_index = q_index
        self._identity_q = bool(np.array_equal(q_index, np.arange(tables.n_dof)))
        self._frame_ids = [model.getFrameId(f"f{f}") for f in range(len(where))]

    def frames(self, q: np.ndarray) -> np.ndarray:
        """(F,B,4,4) world frames of every chain link, pytorch-kinematics' frame order, at q (B,n)."""
        pin, model, data, ids = self._pin, self.model, self.data, self._frame_ids
        B = q.shape[0]
        out = np.empty((len(ids), B, 4, 4))
        for b in range(B):
            qb = q[b] if self._identity_q else q[b, np.argsort(self._q_index)]
            pin.framesForwardKinematics(model, data, qb)
            oMf = data.oMf
            for i, fid in enumerate(ids):
                out[i, b] = oMf[fid].homogeneous
        return out
