"""The robot's chain in our own C++ forward kinematics (``_chain.cpp``): the frames of B arms in one call.

``PinocchioChain`` (pinocchio_chain.py) runs Pinocchio's FK in a few hundred ns, then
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

from types import ModuleType
from typing import TYPE_CHECKING

import numpy as np

from ..._extensions import PYBIND11_HINT
from ..._extensions import load_extension as _load
from ...errors import InputError

if TYPE_CHECKING:
    from .tables import ChainTables

__all__ = ["CompiledChain", "load_extension", "build_hint", "CHAIN_EXTENSION"]

CHAIN_EXTENSION = f"{__package__}._chain"
build_hint = PYBIND11_HINT


def load_extension() -> ModuleType:
    """The ``_chain`` module; ``InputError`` saying how to build it when it is not built."""
    return _load(CHAIN_EXTENSION, "kinematics='compiled'")


class CompiledChain:
    """A robot's pytorch-kinematics chain (its ``tables``) in ``_chain.Chain``: ``frames(q)`` like
    ``PinocchioChain.frames``."""

    def __init__(self, tables: ChainTables) -> None:
        ext = load_extension()
        try:
            self._chain = ext.Chain(tables.offsets_np, tables.parents_np, tables.joint_types_np,
                                    tables.joint_index_np, tables.axes_np)
        except ValueError as e:   # the C++ names the array and the frame or joint
            raise InputError(f"{tables.name}: kinematics='compiled' cannot take this chain: {e}") from None
        if self._chain.num_joints != tables.n_dof:
            raise InputError(f"{tables.name}: the compiled chain has {self._chain.num_joints} joints, "
                             f"the robot {tables.n_dof}")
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
