"""The robot's chain in our own C++ forward kinematics (``_chain.cpp``): the frames of B arms in one call.

``PinocchioChain`` (kinematics_pinocchio.py) runs Pinocchio's FK in a few hundred ns, then
reads the frames out one SE3 and one Python call at a time (~96 µs for yumi_right's 11
frames at B = 10). ``CompiledChain`` hands pytorch-kinematics' own chain arrays (fixed
offsets, parents, joint types and axes) to ``_chain.Chain`` once, and each ``frames(q)``
is one C++ call that fills the whole (F,B,4,4) array, composing each frame as
pytorch-kinematics does (``T[parent] @ offset @ motion(q)``, its axis-angle formula term
for term): equal to its frames to rounding (~1e-16), not bit for bit (glibc's cos and sin).

``Robot.use_kinematics("compiled")`` uses it as "auto" uses Pinocchio, through the same
``CompiledKinematics`` (the Jacobian basis and sphere centres in NumPy). The extension is
optional (setup.py): without it a request for this mode raises ``InputError`` saying how
to build it, never falls back silently.
"""

from __future__ import annotations

from typing import TYPE_CHECKING

import numpy as np
import torch

from ..._extensions import PYBIND11_HINT, load_extension as _load
from ...errors import InputError

if TYPE_CHECKING:
    from ..model import Robot

__all__ = ["CompiledChain", "load_extension", "build_hint"]

_CHAIN = f"{__package__}._chain"
build_hint = PYBIND11_HINT


def load_extension():
    """The ``_chain`` module; ``InputError`` saying how to build it when it is not built."""
    return _load(_CHAIN, "kinematics='compiled'")


def _np(t: torch.Tensor, dtype) -> np.ndarray:
    return np.ascontiguousarray(t.detach().cpu().numpy(), dtype=dtype)


class CompiledChain:
    """``robot``'s pytorch-kinematics chain in ``_chain.Chain``: ``frames(q)`` like ``PinocchioChain.frames``."""

    def __init__(self, robot: "Robot"):
        ext = load_extension()
        chain = robot._chain
        try:
            self._chain = ext.Chain(_np(chain._static_offsets, np.float64), _np(chain._direct_parent_idx, np.int64),
                                    _np(chain.joint_type_indices, np.int64),
                                    _np(chain._joint_indices_clamped, np.int64), _np(chain.axes, np.float64))
        except ValueError as e:   # the C++ names the array and the frame or joint
            raise InputError(f"{robot.name}: kinematics='compiled' cannot take this chain: {e}") from None
        if self._chain.num_joints != robot.n_dof:
            raise InputError(f"{robot.name}: the compiled chain has {self._chain.num_joints} joints, "
                             f"the robot {robot.n_dof}")
        self._frames = self._chain.frames

    @property
    def num_frames(self) -> int:
        return self._chain.num_frames

    def frames(self, q: np.ndarray) -> np.ndarray:
        """(F,B,4,4) world frames of every chain link, pytorch-kinematics' frame order, at q (B,n) float64.

        ``InputError`` (naming q) for a wrong shape or dtype, or a non-finite q."""
        try:
            return self._frames(np.ascontiguousarray(q))
        except ValueError as e:
            raise InputError(f"kinematics='compiled': {e}") from None
