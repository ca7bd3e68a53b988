"""Robot model: URDF -> pytorch-kinematics serial chain, batched FK, point and axis Jacobians.

One control step asks for the frames of many links, the Jacobians of every
collision sphere and of the end effector. ``Robot.kinematics(q)`` runs a single
batched forward-kinematics pass (all link frames at once); every Jacobian is then
assembled from those frames with a few batched tensor ops (geometric Jacobian:
column j of a point p on link L is ``z_j x (p - o_j)`` for a revolute joint j that
moves L, ``z_j`` for a prismatic one, zero otherwise). Everything that does not
depend on q (which joint moves which link, sphere centres and their links) is
stacked once in ``Robot.__init__``.

World frame = the chain's root frame (the URDF root unless ``base_link`` is given).
"""

from __future__ import annotations

import copy
import math
import warnings
import xml.etree.ElementTree as ET
from dataclasses import dataclass
from pathlib import Path
from typing import Mapping, Sequence

import pytorch_kinematics as pk
import torch

from .errors import InputError, UnknownLinkError

__all__ = ["CollisionSphere", "Kinematics", "Robot", "UnknownLinkError", "KNOWN_ROBOTS"]

_ASSETS = Path(__file__).resolve().parent / "assets"




@dataclass(frozen=True)
class CollisionSphere:
    """A sphere rigidly attached to a chain link: ``center`` (3,) in that link's frame, radius in m."""

    link: str
    center: torch.Tensor
    radius: float


# --------------------------------------------------------------------------------------------
# URDF facts that pytorch-kinematics does not keep (limits in q order come from it; sphere
# collisions, and the joints off the chain for mapping their spheres, come from here).

@dataclass(frozen=True)
class _UrdfJoint:
    name: str
    type: str
    parent: str
    child: str
    xyz: tuple[float, float, float]
    rpy: tuple[float, float, float]
    axis: tuple[float, float, float]
    lower: float
    upper: float
    velocity: float


def _floats(text: str | None, default: Sequence[float]) -> tuple[float, ...]:
    return tuple(float(v) for v in text.split()) if text else tuple(default)


def _parse_urdf(text: str):
    """Joints by child link name, and the sphere collisions of every link."""
    root = ET.fromstring(text)
    joints: dict[str, _UrdfJoint] = {}
    for j in root.findall("joint"):
        origin, axis, limit = j.find("origin"), j.find("axis"), j.find("limit")
        jtype = j.get("type")
        unbounded = jtype == "continuous" or limit is None
        joints[j.find("child").get("link")] = _UrdfJoint(
            name=j.get("name"), type=jtype,
            parent=j.find("parent").get("link"), child=j.find("child").get("link"),
            xyz=_floats(origin.get("xyz") if origin is not None else None, (0, 0, 0)),
            rpy=_floats(origin.get("rpy") if origin is not None else None, (0, 0, 0)),
            axis=_floats(axis.get("xyz") if axis is not None else None, (1, 0, 0)),
            lower=-math.inf if unbounded else float(limit.get("lower", 0.0)),
            upper=math.inf if unbounded else float(limit.get("upper", 0.0)),
            velocity=math.inf if limit is None or limit.get("velocity") is None else float(limit.get("velocity")),
        )
    spheres: dict[str, list[tuple[tuple[float, ...], float]]] = {}
    for link in root.findall("link"):
        for col in link.findall("collision"):
            sphere = col.find("geometry/sphere")
            if sphere is None:
                continue
            origin = col.find("origin")
            center = _floats(origin.get("xyz") if origin is not None else None, (0, 0, 0))
            spheres.setdefault(link.get("name"), []).append((center, float(sphere.get("radius"))))
    return joints, spheres


def _build_chain_quietly(text: str) -> pk.Chain:
    """pk.build_chain_from_urdf, without its stderr notes on tags it does not model (material, contact)."""
    try:
        from pytorch_kinematics.urdf_parser_py.xml_reflection import core
    except ImportError:  # another pytorch-kinematics layout: let it print
        return pk.build_chain_from_urdf(text)
    notes: list[str] = []
    previous, core.on_error = core.on_error, notes.append
    try:
        chain = pk.build_chain_from_urdf(text)
    finally:
        core.on_error = previous
    for note in notes:
        if not note.startswith("Unknown tag"):
            warnings.warn(f"URDF parser: {note}", stacklevel=3)
    return chain


def _use_exact_offsets(chain: pk.SerialChain, joints: Mapping[str, _UrdfJoint]) -> None:
    """Give the chain float64-exact joint offsets.

    pytorch-kinematics 0.10 turns URDF origins into float32 transforms before any
    ``.to(float64)``, which leaves ~1e-8 m errors (0.1 m reads 0.10000000149). Its FK
    multiplies ``_static_offsets`` (link offset @ joint offset per frame); we rebuild
    those from the URDF in float64 where the link has no offset of its own (always, for
    URDF). If this pk version lays the chain out differently, keep its values.
    """
    static = getattr(chain, "_static_offsets", None)
    if static is None or static.shape != (len(chain.frame_to_idx), 4, 4):
        return
    exact = static.clone()
    eye = torch.eye(4, dtype=static.dtype, device=static.device)
    for name, f in chain.frame_to_idx.items():
        link_offset = chain.link_offsets[f]
        if f == 0 or name not in joints or (link_offset is not None and not torch.equal(link_offset[0], eye)):
            continue                              # root: identity by construction
        exact[f] = _joint_transform(joints[name], 0.0).to(exact)
    chain._static_offsets = exact


def _joint_transform(j: _UrdfJoint, value: float) -> torch.Tensor:
    """(4,4) float64 transform parent link -> child link of a URDF joint at ``value``."""
    r, p, y = j.rpy
    cr, sr, cp, sp, cy, sy = math.cos(r), math.sin(r), math.cos(p), math.sin(p), math.cos(y), math.sin(y)
    T = torch.eye(4, dtype=torch.float64)
    # URDF rpy: fixed-axis roll, pitch, yaw, i.e. R = Rz(y) Ry(p) Rx(r)
    T[:3, :3] = torch.tensor([[cy * cp, cy * sp * sr - sy * cr, cy * sp * cr + sy * sr],
                              [sy * cp, sy * sp * sr + cy * cr, sy * sp * cr - cy * sr],
                              [-sp, cp * sr, cp * cr]], dtype=torch.float64)
    T[:3, 3] = torch.tensor(j.xyz, dtype=torch.float64)
    axis = torch.tensor(j.axis, dtype=torch.float64)
    axis = axis / axis.norm()
    motion = torch.eye(4, dtype=torch.float64)
    if j.type in ("revolute", "continuous") and value != 0.0:
        K = torch.tensor([[0, -axis[2], axis[1]], [axis[2], 0, -axis[0]], [-axis[1], axis[0], 0]], dtype=torch.float64)
        motion[:3, :3] += math.sin(value) * K + (1 - math.cos(value)) * K @ K
    elif j.type == "prismatic":
        motion[:3, 3] = value * axis
    return T @ motion


# --------------------------------------------------------------------------------------------
# Spheres for the pybullet_data arms, whose URDFs collide with meshes. Centres (m) in each
# link's frame. Fitted once, offline, to the vertices of each link's collision mesh (k-means
# along the link, then a minimax centre per cluster; radius = farthest vertex + 1 mm, rounded
# up), so they enclose every mesh vertex: tests/test_robot.py re-checks that. The static base
# link (panda_link0, lbr_iiwa_link_0) gets none: it cannot move away from anything.
# Panda finger spheres sit on the finger links; Robot.load carries them onto panda_hand with
# the fingers open (0.04 m), as the fingers are not part of q.
_Spheres = dict[str, list[tuple[tuple[float, float, float], float]]]

_PANDA_SPHERES: _Spheres = {
    "panda_link1": [((0.000, -0.075, 0.000), 0.059), ((0.000, -0.001, 0.007), 0.056), ((0.000, 0.000, -0.156), 0.068)],
    "panda_link2": [((0.000, -0.156, 0.000), 0.069), ((0.000, 0.008, 0.001), 0.056), ((0.000, 0.001, 0.075), 0.058)],
    "panda_link3": [((0.083, 0.043, 0.000), 0.071), ((0.000, 0.000, -0.102), 0.060), ((-0.018, -0.005, -0.063), 0.057)],
    "panda_link4": [((0.001, 0.000, 0.043), 0.071), ((-0.082, 0.109, 0.000), 0.059), ((-0.100, 0.068, -0.005), 0.056)],
    "panda_link5": [((0.000, 0.063, 0.004), 0.069), ((0.002, 0.067, -0.216), 0.058), ((0.000, -0.001, -0.242), 0.060)],
    "panda_link6": [((0.080, 0.041, -0.003), 0.061), ((0.073, -0.024, 0.004), 0.067), ((0.008, 0.003, 0.013), 0.065)],
    "panda_link7": [((-0.004, -0.004, 0.071), 0.053), ((0.043, 0.043, 0.079), 0.042)],
    "panda_hand": [((0.000, -0.087, 0.021), 0.049), ((0.000, 0.002, -0.015), 0.051), ((0.001, 0.083, 0.027), 0.044)],
    "panda_leftfinger": [((0.000, 0.014, 0.009), 0.020), ((-0.001, 0.007, 0.044), 0.015)],
    "panda_rightfinger": [((0.000, -0.014, 0.009), 0.020), ((0.001, -0.007, 0.044), 0.015)],
}

_IIWA_SPHERES: _Spheres = {
    "lbr_iiwa_link_1": [((0.000, 0.000, 0.022), 0.095), ((0.000, -0.035, 0.119), 0.094), ((0.000, -0.035, 0.203), 0.094)],
    "lbr_iiwa_link_2": [((0.000, -0.001, 0.042), 0.097), ((0.007, 0.064, 0.030), 0.096), ((-0.001, 0.172, 0.003), 0.091)],
    "lbr_iiwa_link_3": [((0.000, 0.046, 0.216), 0.084), ((-0.001, 0.026, 0.148), 0.086), ((0.000, 0.000, 0.041), 0.086)],
    "lbr_iiwa_link_4": [((0.000, 0.160, 0.001), 0.081), ((0.002, 0.071, 0.030), 0.084), ((0.000, -0.001, 0.042), 0.082)],
    "lbr_iiwa_link_5": [((0.000, 0.068, 0.194), 0.084), ((-0.008, 0.047, 0.059), 0.078), ((0.000, 0.000, 0.030), 0.078)],
    "lbr_iiwa_link_6": [((-0.001, -0.023, 0.000), 0.080), ((0.002, 0.028, -0.011), 0.084)],
    "lbr_iiwa_link_7": [((0.000, 0.000, 0.006), 0.054)],
}


# --------------------------------------------------------------------------------------------

class Kinematics:
    """All link frames of one batched FK pass at ``q``, and Jacobians assembled from them.

    Outputs have a leading batch dimension B; when ``robot.kinematics`` got an
    unbatched ``q`` (n,), every output is unbatched too. Points and axes are given
    in the link's own frame; results are in the world (chain root) frame. Results
    may share memory with cached intermediates: do not modify them in place.
    """

    def __init__(self, robot: "Robot", q: torch.Tensor, frames: torch.Tensor, batched: bool):
        self.robot = robot
        self.q = q if batched else q[0]
        self._frames = frames            # (F,B,4,4), pytorch-kinematics frame order
        self._batched = batched
        self._basis = None               # (B,4,3n) Jacobian basis, built on first Jacobian
        self._centers = None             # (B,S,4) homogeneous sphere centres, built on first use

    # ---- helpers -------------------------------------------------------------------------

    def _out(self, t: torch.Tensor) -> torch.Tensor:
        return t if self._batched else t[0]

    def _homogeneous(self, value, name: str, w: float) -> torch.Tensor:
        """A link-frame point (w=1) or direction (w=0) as (4,) or (B,4) in the robot's dtype/device."""
        r = self.robot
        if value is None:
            if w == 1.0:
                return r._origin_h
            raise InputError(f"{name} is required")
        v = torch.as_tensor(value, dtype=r.dtype, device=r.device)
        B = self._frames.shape[1]
        if not (v.shape == (3,) or (v.ndim == 2 and v.shape[-1] == 3 and v.shape[0] in (1, B))):
            expected = f"(3,) or ({B}, 3)" if self._batched else "(3,)"
            raise InputError(f"{name}: expected shape {expected}, got shape {tuple(v.shape)}")
        return torch.cat([v, v.new_full(v.shape[:-1] + (1,), w)], dim=-1)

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
            r = self.robot
            T = r._select(self._frames, r._dof_frames, r._dof_run)   # (n,B,4,4) joint frames
            B = T.shape[1]
            if r._axis_column is not None:                     # every axis is +-e_k: a column of R
                zT = T[..., :3, r._axis_column].permute(1, 2, 0)  # (B,3,n) world axes
                if r._axis_sign is not None:
                    zT = zT * r._axis_sign
            else:
                zT = torch.einsum("nbij,nj->bin", T[..., :3, :3], r._dof_axes)
            oT = T[..., :3, 3].permute(1, 2, 0)                 # (B,3,n) world joint origins
            zxe = zT.index_select(1, r._cross_index) * r._cross_sign   # (B,9,n): rows (l,i) of z_j x e_l
            w = torch.linalg.cross(oT, zT, dim=1)               # (B,3,n): o_j x z_j
            if not r._all_revolute:
                zxe = zxe * r._dof_revolute_f
                w = torch.where(r._dof_revolute, w, zT)
            self._basis = torch.cat([zxe, w], dim=1).view(B, 4, -1)
        return self._basis

    def _columns(self, v_h: torch.Tensor, mask: torch.Tensor) -> torch.Tensor:
        """Jacobians (B,P,3,n) of homogeneous world vectors v_h (B,P,4); mask (P*3*n,) keeps ancestors."""
        B, P = v_h.shape[:2]
        J = v_h @ self._jacobian_basis()                       # (B,P,3n), fresh: safe to mask in place
        # mask on the flat layout: broadcasting over small inner dims is several times slower
        J.view(B, -1).mul_(mask)
        return J.view(B, P, 3, self.robot.n_dof)

    # ---- frames and points ---------------------------------------------------------------

    def transform(self, link: str) -> torch.Tensor:
        """(B,4,4) pose of ``link``'s frame in the world frame."""
        return self._out(self._frames[self.robot._frame(link)])

    def position(self, link: str, point=None) -> torch.Tensor:
        """(B,3) world position of ``point`` (3,) or (B,3), given in ``link``'s frame (default: its origin)."""
        p = self._apply(self.robot._frame(link), self._homogeneous(point, "point", 1.0))
        return self._out(p[..., :3])

    def point_jacobian(self, link: str, point=None) -> torch.Tensor:
        """(B,3,n) d p_world / dq of ``point`` fixed in ``link``'s frame (default: its origin)."""
        f = self.robot._frame(link)
        return self._out(self._point_jacobian(f, self._homogeneous(point, "point", 1.0)))

    def _point_jacobian(self, f: int, point_h: torch.Tensor) -> torch.Tensor:
        p = self._apply(f, point_h)                            # (B,4), last entry 1
        return self._columns(p.unsqueeze(1), self.robot._ancestors_flat[f])[:, 0]

    def axis(self, link: str, axis_local) -> torch.Tensor:
        """(B,3) world direction of the link-fixed vector ``axis_local`` (3,) or (B,3)."""
        a = self._apply(self.robot._frame(link), self._homogeneous(axis_local, "axis_local", 0.0))
        return self._out(a[..., :3])

    def axis_jacobian(self, link: str, axis_local) -> torch.Tensor:
        """(B,3,n) d axis_world / dq: column j is ``z_j x a_world`` for revolute ancestors j, else 0."""
        f = self.robot._frame(link)
        a = self._apply(f, self._homogeneous(axis_local, "axis_local", 0.0))   # (B,4), last entry 0
        return self._out(self._columns(a.unsqueeze(1), self.robot._ancestors_flat[f])[:, 0])

    # ---- collision spheres and end effector ----------------------------------------------

    def _sphere_centers_h(self) -> torch.Tensor:
        if self._centers is None:
            r = self.robot
            r._require_spheres()
            T = r._select(self._frames, r._sphere_frames, None)  # (S,B,4,4)
            S, B = T.shape[:2]
            # S matrix-vector products over B*4 rows each; the result is a (B,S,4) view
            self._centers = torch.bmm(T.view(S, B * 4, 4), r._sphere_local_h).view(S, B, 4).transpose(0, 1)
        return self._centers

    def sphere_centers(self) -> torch.Tensor:
        """(B,S,3) world centres of ``robot.collision_spheres``, in that order."""
        return self._out(self._sphere_centers_h()[..., :3])

    def sphere_jacobians(self) -> torch.Tensor:
        """(B,S,3,n) point Jacobians of all collision-sphere centres at once."""
        return self._out(self._columns(self._sphere_centers_h(), self.robot._sphere_mask_flat))

    def ee_position(self) -> torch.Tensor:
        """(B,3) world position of the end-effector point (``ee_link`` + ``tcp_offset``)."""
        r = self.robot
        return self._out(self._apply(r._ee_frame, r._tcp_h)[..., :3])

    def ee_jacobian(self) -> torch.Tensor:
        """(B,3,n) point Jacobian of the end-effector point."""
        r = self.robot
        return self._out(self._point_jacobian(r._ee_frame, r._tcp_h))


class Robot:
    """A serial arm: joint order, limits, home pose, collision spheres, and batched kinematics.

    Build with :meth:`Robot.load` (known robots) or :meth:`Robot.from_urdf`. Tensors
    are float64 on the CPU unless :meth:`to` says otherwise.
    """

    def __init__(self, *, name: str, urdf_path: Path, chain: pk.SerialChain, ee_link: str,
                 tcp_offset: torch.Tensor, q_lower: torch.Tensor, q_upper: torch.Tensor,
                 qd_max: torch.Tensor, q_home: torch.Tensor, collision_spheres: list[CollisionSphere],
                 off_chain_joint_positions: Mapping[str, float] | None = None):
        self.name = name
        # Joints off the chain (fingers) held at these values: where the collision spheres were placed,
        # and where a simulator holds them (scene.json records them for a replay).
        self.off_chain_joint_positions: dict[str, float] = {str(k): float(v) for k, v in
                                                             (off_chain_joint_positions or {}).items()}
        self.urdf_path = Path(urdf_path).resolve()
        self._chain = chain
        self.dtype = chain.dtype
        self.device = torch.device(chain.device)
        dd = dict(dtype=self.dtype, device=self.device)

        self.joint_names: list[str] = list(chain.get_joint_parameter_names())
        self.n_dof = len(self.joint_names)
        self._frame_index: dict[str, int] = dict(chain.frame_to_idx)
        # link_names in chain order root -> end link
        self.link_names: list[str] = sorted(self._frame_index, key=self._frame_index.get)
        self.ee_link = ee_link
        self._ee_frame = self._frame(ee_link)
        self.tcp_offset = tcp_offset.to(**dd)
        self.q_lower, self.q_upper = q_lower.to(**dd), q_upper.to(**dd)
        self.qd_max, self.q_home = qd_max.to(**dd), q_home.to(**dd)
        self.collision_spheres = [CollisionSphere(s.link, s.center.to(**dd), float(s.radius)) for s in collision_spheres]
        self._origin_h = torch.tensor([0.0, 0.0, 0.0, 1.0], **dd)
        self._tcp_h = torch.cat([self.tcp_offset, self._origin_h[3:]])

        # Joint j acts in the frame of its child link: that frame's origin and (local) axis.
        joint_of_frame = chain.joint_indices.tolist()
        self._dof_frames = torch.tensor([joint_of_frame.index(j) for j in range(self.n_dof)],
                                        dtype=torch.long, device=self.device)
        self._dof_axes = chain.axes.to(**dd)
        types = [chain.find_frame(self.link_names[f]).joint.joint_type for f in self._dof_frames.tolist()]
        self._dof_revolute = torch.tensor([t == "revolute" for t in types], device=self.device)
        self._all_revolute = bool(self._dof_revolute.all())
        self._dof_revolute_f = self._dof_revolute.to(self.dtype)
        # z x e_l for l = x, y, z is (0, z2, -z1), (-z2, 0, z0), (z1, -z0, 0): signed picks of z
        self._cross_index = torch.tensor([0, 2, 1, 2, 0, 0, 1, 0, 0], device=self.device)
        self._cross_sign = torch.tensor([0, 1, -1, -1, 0, 1, 1, -1, 0], **dd).unsqueeze(-1)
        # joint frames as a slice of the FK output when they are consecutive (serial chains)
        idx = self._dof_frames.tolist()
        self._dof_run = (idx[0], idx[-1] + 1) if idx and idx == list(range(idx[0], idx[-1] + 1)) else None
        # axes that are all +-e_k (the usual URDF case) are read off a column of R, no product needed
        ax = self._dof_axes
        k = int(ax[0].abs().argmax()) if self.n_dof else 0
        unit = torch.zeros_like(ax)
        unit[:, k] = 1.0
        self._axis_column, self._axis_sign = None, None
        if self.n_dof and torch.equal(ax.abs(), unit):
            self._axis_column = k
            if bool((ax[:, k] < 0).any()):
                self._axis_sign = ax[:, k].clone()
        # _ancestors[f, j] = 1 where joint j moves frame f (the frame of joint j itself included)
        anc = torch.zeros(len(self.link_names), self.n_dof, **dd)
        for f, path in enumerate(chain.parents_indices):
            for g in path.tolist():
                if joint_of_frame[g] >= 0:
                    anc[f, joint_of_frame[g]] = 1.0
        self._ancestors = anc
        self._ancestors_flat = anc.unsqueeze(1).expand(-1, 3, -1).reshape(len(anc), -1)   # (F,3n)

        # Spheres stacked for one batched pass.
        S = self.collision_spheres
        sphere_frames = [self._frame(s.link) for s in S]
        self._sphere_frames = torch.tensor(sphere_frames, dtype=torch.long, device=self.device)
        local = torch.stack([s.center for s in S]) if S else torch.zeros(0, 3, **dd)
        self._sphere_local_h = torch.cat([local, torch.ones(len(S), 1, **dd)], dim=1).unsqueeze(-1)  # (S,4,1)
        self.sphere_radii = torch.tensor([s.radius for s in S], **dd)
        self._sphere_mask_flat = self._ancestors_flat[self._sphere_frames].reshape(-1)   # (S*3n,)

    # ---- construction --------------------------------------------------------------------

    @classmethod
    def from_urdf(cls, path, end_link: str, base_link: str | None = None, tcp_offset=(0.0, 0.0, 0.0), *,
                  name: str | None = None, q_home=None, collision_spheres=None,
                  off_chain_joint_positions: Mapping[str, float] | None = None,
                  dtype: torch.dtype = torch.float64, device=None) -> "Robot":
        """The serial chain ``base_link`` (default: URDF root) -> ``end_link`` of a URDF.

        Joints off that chain (fingers, other branches) are not part of q.
        ``collision_spheres``: ``None`` takes the URDF's ``<sphere>`` collisions; or
        give ``{link: [(center, radius), ...]}`` or a list of :class:`CollisionSphere`.
        Spheres on links off the chain are carried onto their nearest chain ancestor,
        with the off-chain joints at ``off_chain_joint_positions`` (default 0).
        ``q_home`` defaults to the middle of the joint limits.
        """
        path = Path(path).resolve()
        if not path.is_file():
            raise FileNotFoundError(f"URDF not found: {path}")
        text = path.read_text()
        full = _build_chain_quietly(text)
        all_links = full.get_link_names()
        for arg, link in (("end_link", end_link), ("base_link", base_link)):
            if link is not None and link not in all_links:
                raise UnknownLinkError(f"{arg}: unknown link {link!r} in {path.name}; valid links: {all_links}")
        try:
            chain = pk.SerialChain(full, end_link, base_link or "")
        except (KeyError, ValueError) as e:
            raise InputError(f"no serial chain from {base_link!r} to {end_link!r} in {path.name}: {e}") from e
        chain = chain.to(dtype=dtype, device=device if device is not None else "cpu")
        chain_links = set(chain.frame_to_idx)

        joints, urdf_spheres = _parse_urdf(text)
        _use_exact_offsets(chain, joints)
        names = chain.get_joint_parameter_names()
        by_name = {j.name: j for j in joints.values()}
        lower = torch.tensor([by_name[n].lower for n in names], dtype=torch.float64)
        upper = torch.tensor([by_name[n].upper for n in names], dtype=torch.float64)
        qd_max = torch.tensor([by_name[n].velocity for n in names], dtype=torch.float64)

        if q_home is None:
            q_home = torch.where(torch.isfinite(lower) & torch.isfinite(upper), (lower + upper) / 2, torch.zeros_like(lower))
        q_home = torch.as_tensor(q_home, dtype=torch.float64).reshape(-1)
        if q_home.shape != (len(names),):
            raise InputError(f"q_home: expected shape ({len(names)},), got shape {tuple(q_home.shape)}")
        if ((q_home < lower) | (q_home > upper)).any():
            bad = [n for n, v, lo, hi in zip(names, q_home, lower, upper) if not lo <= v <= hi]
            raise InputError(f"q_home is outside the joint limits at {bad}")

        tcp = torch.as_tensor(tcp_offset, dtype=torch.float64)
        if tcp.shape != (3,):
            raise InputError(f"tcp_offset: expected shape (3,), got shape {tuple(tcp.shape)}")

        if collision_spheres is None:
            collision_spheres = urdf_spheres
        spheres = _chain_spheres(collision_spheres, chain_links, joints, off_chain_joint_positions or {}, path.name)

        return cls(name=name or ET.fromstring(text).get("name") or path.stem, urdf_path=path, chain=chain,
                   ee_link=end_link, tcp_offset=tcp, q_lower=lower, q_upper=upper, qd_max=qd_max,
                   q_home=q_home, collision_spheres=spheres, off_chain_joint_positions=off_chain_joint_positions)

    @classmethod
    def load(cls, name: str, dtype: torch.dtype = torch.float64, device=None) -> "Robot":
        """One of the known robots (``KNOWN_ROBOTS``): "yumi_right", "panda", "iiwa"."""
        if name not in KNOWN_ROBOTS:
            raise InputError(f"unknown robot {name!r}; known robots: {sorted(KNOWN_ROBOTS)}")
        spec = KNOWN_ROBOTS[name]
        return cls.from_urdf(spec["urdf"](), spec["end_link"], spec.get("base_link"), spec.get("tcp_offset", (0, 0, 0)),
                             name=name, q_home=spec["q_home"], collision_spheres=spec.get("collision_spheres"),
                             off_chain_joint_positions=spec.get("off_chain_joint_positions"),
                             dtype=dtype, device=device)

    def to(self, device=None, dtype=None) -> "Robot":
        """A copy of this robot with its chain and tensors on ``device`` / in ``dtype``."""
        chain = copy.deepcopy(self._chain).to(dtype=dtype or self.dtype,
                                              device=torch.device(device) if device is not None else self.device)
        return Robot(name=self.name, urdf_path=self.urdf_path, chain=chain, ee_link=self.ee_link,
                     tcp_offset=self.tcp_offset, q_lower=self.q_lower, q_upper=self.q_upper,
                     qd_max=self.qd_max, q_home=self.q_home, collision_spheres=self.collision_spheres,
                     off_chain_joint_positions=self.off_chain_joint_positions)

    # ---- kinematics ----------------------------------------------------------------------

    def reach(self) -> tuple[torch.Tensor, float]:
        """(origin (3,), radius): every end-effector position the arm can take lies within ``radius`` (m) of
        ``origin``, the chain's root link.

        Each link's frame sits at a fixed offset in its parent's, so the sum of those
        offsets (and the TCP offset) bounds how far the end effector can get: a loose
        bound, good for telling a target 8 m away from one 0.3 m away.
        """
        kin = self.kinematics(self.q_home)
        points = torch.stack([kin.position(link) for link in self.link_names] + [kin.ee_position()])
        return points[0], float((points[1:] - points[:-1]).norm(dim=1).sum())

    def kinematics(self, q) -> Kinematics:
        """One batched FK pass at q (B,n) or (n,); returns the frames and their Jacobians."""
        q = torch.as_tensor(q)
        if q.ndim not in (1, 2) or q.shape[-1] != self.n_dof:
            raise InputError(f"q: expected shape ({self.n_dof},) or (B, {self.n_dof}) for the joints "
                             f"{self.joint_names}, got shape {tuple(q.shape)}")
        batched = q.ndim == 2
        q = q.to(dtype=self.dtype, device=self.device)
        q2 = q if batched else q.unsqueeze(0)
        return Kinematics(self, q2, self._chain.forward_kinematics_tensor(q2), batched)

    @staticmethod
    def _select(frames: torch.Tensor, index: torch.Tensor, run: tuple[int, int] | None) -> torch.Tensor:
        """frames[index] along dim 0: a view when ``run`` says the index is the range run[0]:run[1]."""
        return frames[run[0] : run[1]] if run is not None else frames.index_select(0, index)

    def _frame(self, link: str) -> int:
        try:
            return self._frame_index[link]
        except (KeyError, TypeError):
            raise UnknownLinkError(f"unknown link {link!r} for robot {self.name!r}; "
                                   f"valid links: {self.link_names}") from None

    def _require_spheres(self) -> None:
        if not self.collision_spheres:
            raise InputError(f"robot {self.name!r} has no collision spheres: its URDF has no <sphere> "
                             "collisions on chain links; pass collision_spheres= to Robot.from_urdf")

    def __repr__(self) -> str:
        return (f"Robot({self.name!r}, n_dof={self.n_dof}, ee_link={self.ee_link!r}, "
                f"spheres={len(self.collision_spheres)}, dtype={self.dtype}, device={self.device})")


def _chain_spheres(spec, chain_links: set[str], joints: Mapping[str, _UrdfJoint],
                   off_chain_q: Mapping[str, float], urdf_name: str) -> list[CollisionSphere]:
    """Sphere list on chain links; spheres on off-chain links are moved onto their chain ancestor."""
    if isinstance(spec, Mapping):
        items = [(link, c, r) for link, lst in spec.items() for c, r in lst]
    else:
        items = [(s.link, s.center, s.radius) for s in spec]
    known_joints = {j.name for j in joints.values()}
    unknown = sorted(set(off_chain_q) - known_joints)
    if unknown:
        raise InputError(f"off_chain_joint_positions: unknown joints {unknown} in {urdf_name}")
    out = []
    for link, center, radius in items:
        c = torch.as_tensor(center, dtype=torch.float64).reshape(-1)
        if c.shape != (3,) or not float(radius) > 0:
            raise InputError(f"collision sphere on {link!r}: need a (3,) center and a positive radius, "
                             f"got center shape {tuple(c.shape)}, radius {radius}")
        T = torch.eye(4, dtype=torch.float64)
        host = link
        while host not in chain_links:
            j = joints.get(host)
            if j is None:  # reached the URDF root without meeting the chain: not on this arm
                break
            T = _joint_transform(j, float(off_chain_q.get(j.name, 0.0))) @ T
            host = j.parent
        if host not in chain_links:
            continue
        c = T[:3, :3] @ c + T[:3, 3]
        out.append(CollisionSphere(host, c, float(radius)))
    return out


def _pybullet_urdf(relative: str) -> Path:
    import pybullet_data  # imported lazily: only the pybullet_data robots need it

    return Path(pybullet_data.getDataPath()) / relative


_DEG = math.pi / 180

# name -> how to build it. q_home values are in q (kinematic-chain) order.
KNOWN_ROBOTS: dict[str, dict] = {
    "yumi_right": dict(
        urdf=lambda: _ASSETS / "yumi" / "yumi_right.urdf",
        end_link="gripper_r_tcp",               # fingertip TCP link: 114.2 mm from the flange
        off_chain_joint_positions={"gripper_r_joint": 0.025, "gripper_r_joint_m": 0.025},  # fingers open
        q_home=[0.0, -40 * _DEG, -60 * _DEG, 30 * _DEG, 0.0, 30 * _DEG, 0.0],
    ),
    "panda": dict(
        urdf=lambda: _pybullet_urdf("franka_panda/panda.urdf"),
        end_link="panda_hand",
        tcp_offset=(0.0, 0.0, 0.105),           # the URDF's panda_grasptarget, between the fingertips
        q_home=[0.0, -math.pi / 4, 0.0, -3 * math.pi / 4, 0.0, math.pi / 2, math.pi / 4],
        collision_spheres=_PANDA_SPHERES,
        off_chain_joint_positions={"panda_finger_joint1": 0.04, "panda_finger_joint2": 0.04},
    ),
    "iiwa": dict(
        urdf=lambda: _pybullet_urdf("kuka_iiwa/model.urdf"),
        end_link="lbr_iiwa_link_7",
        q_home=[0.0, 30 * _DEG, 0.0, -90 * _DEG, 0.0, 60 * _DEG, 0.0],
        collision_spheres=_IIWA_SPHERES,
    ),
}
