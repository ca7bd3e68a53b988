"""The robot: its model (``Robot``, ``CollisionSphere``), the robots known by name, URDF reading, the sphere fit,
and the kinematics back-ends (``robot.kinematics``)."""

from ..errors import UnknownLinkError
from .kinematics import Kinematics
from .known import KNOWN_ROBOTS
from .model import CollisionSphere, Robot

__all__ = ["CollisionSphere", "Kinematics", "Robot", "UnknownLinkError", "KNOWN_ROBOTS"]
