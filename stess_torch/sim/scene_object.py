"""A dynamic rigid body of a scene: what the robot may touch and pick up (the grasp experiments' object)."""

from __future__ import annotations

from dataclasses import dataclass

import torch

from ..errors import InputError
from ..geometry import Box, Sphere, primitive_from_dict, primitive_to_dict, quaternion_to_matrix
from .scene_values import floats, unit_quaternion

__all__ = ["PART_TYPES", "SceneObject"]

PART_TYPES = (Box, Sphere)


@dataclass(eq=False)
class SceneObject:
    """A dynamic rigid body the robot may touch and pick up (not an obstacle).

    Args:
        parts: name -> ``Box`` or ``Sphere`` in the object's own frame (a compound shape).
        position: (3,) world position of the object frame at the start of every roll-out.
        orientation: (4,) unit quaternion (x, y, z, w) of that frame.
        mass: kg, spread over the parts by volume; friction: Coulomb coefficient.
        no_contact_links: robot links the object does not collide with in the
            simulator (the YuMi palm: its collision spheres over-cover the real
            gripper body in front of which the fingers close).
        rgba: drawing color.
    """

    parts: dict
    position: tuple = (0.0, 0.0, 0.0)
    orientation: tuple = (0.0, 0.0, 0.0, 1.0)
    mass: float = 0.1
    friction: float = 1.0
    no_contact_links: tuple = ()
    rgba: tuple = (0.8, 0.55, 0.3, 1.0)

    def __post_init__(self):
        if not isinstance(self.parts, dict) or not self.parts:
            raise InputError("SceneObject.parts must be a non-empty dict name -> Box or Sphere")
        for name, prim in self.parts.items():
            if not isinstance(prim, PART_TYPES):
                raise InputError(f"SceneObject part {name!r} is a {type(prim).__name__}; supported: Box, Sphere")
        self.position = floats(self.position, "object position", 3)
        self.orientation = unit_quaternion(self.orientation, "SceneObject.orientation")
        if not self.mass > 0:
            raise InputError(f"SceneObject.mass must be positive, got {self.mass}")
        if not self.friction >= 0:
            raise InputError(f"SceneObject.friction must be >= 0, got {self.friction}")
        self.mass, self.friction = float(self.mass), float(self.friction)
        self.no_contact_links = tuple(str(n) for n in self.no_contact_links)
        self.rgba = floats(self.rgba, "object rgba", 4)

    @property
    def rotation(self) -> torch.Tensor:
        """(3,3) object frame -> world."""
        return quaternion_to_matrix(list(self.orientation))

    def to_world(self, x) -> torch.Tensor:
        """Object-frame points x (...,3) in the world frame at the start pose."""
        x = torch.as_tensor(x, dtype=torch.float64)
        return x @ self.rotation.T + torch.tensor(self.position, dtype=torch.float64)

    def world_parts(self) -> dict[str, Box | Sphere]:
        """The parts as world-frame primitives at the start pose (for geometry checks and drawing)."""
        R = self.rotation
        out: dict[str, Box | Sphere] = {}
        for name, p in self.parts.items():
            if isinstance(p, Box):
                assert p.rotation is not None   # Box.__post_init__ sets it
                out[name] = Box(self.to_world(p.center), p.half_extents, R @ p.rotation)
            else:
                out[name] = Sphere(self.to_world(p.center), p.radius)
        return out

    def to_dict(self, name: str) -> dict:
        return {"name": name, "position": list(self.position), "orientation": list(self.orientation),
                "mass": self.mass, "friction": self.friction, "no_contact_links": list(self.no_contact_links),
                "rgba": list(self.rgba), "parts": [primitive_to_dict(n, p) for n, p in self.parts.items()]}

    @classmethod
    def from_dict(cls, d: dict) -> SceneObject:
        if "parts" not in d:
            raise InputError(f"scene.json object {d.get('name', '?')!r} lacks key 'parts'")
        parts = {e["name"]: primitive_from_dict(e) for e in d["parts"]}
        return cls(parts, d.get("position", (0, 0, 0)), d.get("orientation", (0, 0, 0, 1)), d.get("mass", 0.1),
                   d.get("friction", 1.0), tuple(d.get("no_contact_links", ())), d.get("rgba", (0.8, 0.55, 0.3, 1)))
