"""The robot's kinematics back-ends: the frames of a batch of arms, and the Jacobians assembled from them.

``ChainTables`` (tables.py): what every back-end needs of the robot, built once (``robot.tables``); the
back-ends take it, never the ``Robot``, so nothing here imports the model above.
``Kinematics`` (torch_kinematics.py): pytorch-kinematics' frames, every Jacobian from them in torch.
``CompiledKinematics`` (compiled_kinematics.py): the frames of a compiled chain, the Jacobian basis in NumPy;
the chains: ``PinocchioChain`` (pinocchio_chain.py) and our C++ ``CompiledChain`` (compiled_chain.py,
_chain.cpp). _clearance.cpp: the C++ rows (points, axes, SphereClearance's) from any of these frames.
"""

from .compiled_chain import CompiledChain
from .compiled_kinematics import CompiledKinematics, FramesSource
from .pinocchio_chain import PinocchioChain, pinocchio_available
from .tables import ChainTables
from .torch_kinematics import ROWS_EXTENSION, Kinematics, rows_extension

__all__ = ["ChainTables", "Kinematics", "CompiledKinematics", "FramesSource", "PinocchioChain", "CompiledChain",
           "pinocchio_available", "ROWS_EXTENSION", "rows_extension"]
