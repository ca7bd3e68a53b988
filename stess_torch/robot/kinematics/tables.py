"""ChainTables: what the kinematics back-ends need of a robot, built once (nothing here depends on q).

Which joint moves which frame, the joint frames and axes, the collision spheres stacked for one batched
pass, the end-effector point, and NumPy copies of them for the compiled paths: the equivalent of what
pytorch-kinematics keeps on its ``Chain`` for its own forward pass. Every back-end (``Kinematics``,
``CompiledKinematics``, ``PinocchioChain``, ``CompiledChain``) takes one of these, never the ``Robot``
that owns it (``robot.tables``), so the kinematics sit below the robot model and import nothing of it.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np
import pytorch_kinematics as pk
import torch

from ...errors import InputError, UnknownLinkError

__all__ = ["ChainTables"]


@dataclass(eq=False)
class ChainTables:
    """The q-independent tables of one chain, its collision spheres and end-effector point.

    Tensors are in the chain's dtype and on its device; the ``*_np`` fields are their NumPy copies
    (CPU) for the compiled paths. Build with :meth:`build`. Not frozen: a test may swap one array
    for a bad one to see the C++ name it.
    """

    name: str                          # the robot's name and URDF file name: for messages
    urdf_name: str
    chain: pk.SerialChain
    dtype: torch.dtype
    device: torch.device
    joint_names: list[str]
    n_dof: int
    frame_index: dict[str, int]        # link -> frame number (pytorch-kinematics' frame order)
    link_names: list[str]              # in frame order, root -> end link
    ee_frame: int
    tcp_offset: torch.Tensor           # (3,) end-effector point in ee_link's frame
    origin_h: torch.Tensor             # (4,) [0, 0, 0, 1]: a link's origin
    tcp_h: torch.Tensor                # (4,) [tcp_offset, 1]
    # Joint j acts in the frame of its child link: that frame's number and (local) axis.
    dof_frames: torch.Tensor           # (n,) long
    dof_axes: torch.Tensor             # (n,3)
    dof_revolute: torch.Tensor         # (n,) bool
    dof_revolute_f: torch.Tensor       # (n,) the same in dtype
    all_revolute: bool
    cross_index: torch.Tensor          # (9,) z x e_l for l = x, y, z as signed picks of z
    cross_sign: torch.Tensor           # (9,1)
    dof_run: tuple[int, int] | None    # the joint frames as a slice (f0, f1) where they are consecutive
    axis_column: int | None            # k where every axis is +-e_k: read off a column of R
    axis_sign: torch.Tensor | None     # (n,) the signs, where some axis is -e_k
    ancestors: torch.Tensor            # (F,n) 1 where joint j moves frame f (its own frame included)
    ancestors_flat: torch.Tensor       # (F,3n) the same for each of x, y, z
    sphere_frames: torch.Tensor        # (S,) long
    sphere_local_h: torch.Tensor       # (S,4,1) homogeneous centres in their link's frame
    sphere_radii: torch.Tensor         # (S,)
    sphere_mask: torch.Tensor          # (S,3n) ancestors_flat of each sphere's frame
    sphere_mask_flat: torch.Tensor     # (S*3n,)
    # NumPy copies (compiled_kinematics.py and the C++ rows, _clearance.cpp)
    dof_frames_np: np.ndarray
    dof_axes_np: np.ndarray
    axis_sign_np: np.ndarray | None
    cross_index_np: np.ndarray
    cross_sign_np: np.ndarray
    dof_revolute_np: np.ndarray
    sphere_frames_np: np.ndarray
    sphere_local_np: np.ndarray        # (S,4,1)
    sphere_local3_np: np.ndarray       # (S,3)
    ancestors_np: np.ndarray           # (F,n) bool
    tcp_np: np.ndarray                 # (1,3) float64
    origin_np: np.ndarray              # (1,3) zeros
    # The chain's own arrays in float64 for the compiled chains (Pinocchio's model, _chain.cpp)
    offsets_np: np.ndarray             # (F,4,4) each frame's fixed offset in its parent's
    parents_np: np.ndarray             # (F,) int64, -1 for the root
    joint_types_np: np.ndarray         # (F,) int64: 0 fixed, 1 revolute, 2 prismatic
    joint_index_np: np.ndarray         # (F,) int64: frame f's joint number (clamped to >= 0)
    axes_np: np.ndarray                # (n,3) float64

    @classmethod
    def build(cls, chain: pk.SerialChain, *, ee_link: str, tcp_offset: torch.Tensor, sphere_links: Sequence[str],
              sphere_centers: torch.Tensor, sphere_radii: Sequence[float], name: str,
              urdf_name: str) -> ChainTables:
        """The tables of ``chain`` (its dtype, its device), spheres ``sphere_centers`` (S,3) on ``sphere_links``."""
        dtype, device = chain.dtype, torch.device(chain.device)
        dd = dict(dtype=dtype, device=device)
        joint_names = list(chain.get_joint_parameter_names())
        n = len(joint_names)
        frame_index: dict[str, int] = dict(chain.frame_to_idx)
        link_names = sorted(frame_index, key=frame_index.__getitem__)

        def frame(link: str) -> int:
            return _frame(frame_index, link, name, link_names)

        ee_frame = frame(ee_link)   # an unknown end link is named before an unknown sphere link
        tcp = tcp_offset.to(**dd)
        origin_h = torch.tensor([0.0, 0.0, 0.0, 1.0], **dd)

        joint_of_frame = chain.joint_indices.tolist()
        dof_frames = torch.tensor([joint_of_frame.index(j) for j in range(n)], dtype=torch.long, device=device)
        dof_axes = chain.axes.to(**dd)
        types = [chain.find_frame(link_names[f]).joint.joint_type for f in dof_frames.tolist()]
        dof_revolute = torch.tensor([t == "revolute" for t in types], device=device)
        idx = dof_frames.tolist()
        dof_run = (idx[0], idx[-1] + 1) if idx and idx == list(range(idx[0], idx[-1] + 1)) else None
        # axes that are all +-e_k (the usual URDF case) are read off a column of R, no product needed
        k = int(dof_axes[0].abs().argmax()) if n else 0
        unit = torch.zeros_like(dof_axes)
        unit[:, k] = 1.0
        axis_column, axis_sign = None, None
        if n and torch.equal(dof_axes.abs(), unit):
            axis_column = k
            if bool((dof_axes[:, k] < 0).any()):
                axis_sign = dof_axes[:, k].clone()
        anc = torch.zeros(len(link_names), n, **dd)
        for f, path in enumerate(chain.parents_indices):
            for g in path.tolist():
                if joint_of_frame[g] >= 0:
                    anc[f, joint_of_frame[g]] = 1.0
        ancestors_flat = anc.unsqueeze(1).expand(-1, 3, -1).reshape(len(anc), -1)   # (F,3n)

        sphere_frames = torch.tensor([frame(link) for link in sphere_links], dtype=torch.long, device=device)
        local = sphere_centers.to(**dd)
        sphere_local_h = torch.cat([local, torch.ones(len(local), 1, **dd)], dim=1).unsqueeze(-1)  # (S,4,1)
        sphere_mask = ancestors_flat[sphere_frames]

        def np64(t: torch.Tensor) -> np.ndarray:
            return np.ascontiguousarray(t.detach().cpu().to(torch.float64).numpy())

        cross_index = torch.tensor([0, 2, 1, 2, 0, 0, 1, 0, 0], device=device)
        cross_sign = torch.tensor([0, 1, -1, -1, 0, 1, 1, -1, 0], **dd).unsqueeze(-1)
        return cls(
            name=name, urdf_name=urdf_name, chain=chain, dtype=dtype, device=device, joint_names=joint_names,
            n_dof=n, frame_index=frame_index, link_names=link_names, ee_frame=ee_frame, tcp_offset=tcp,
            origin_h=origin_h, tcp_h=torch.cat([tcp, origin_h[3:]]),
            dof_frames=dof_frames, dof_axes=dof_axes, dof_revolute=dof_revolute,
            dof_revolute_f=dof_revolute.to(dtype), all_revolute=bool(dof_revolute.all()), cross_index=cross_index,
            cross_sign=cross_sign, dof_run=dof_run, axis_column=axis_column, axis_sign=axis_sign, ancestors=anc,
            ancestors_flat=ancestors_flat, sphere_frames=sphere_frames, sphere_local_h=sphere_local_h,
            sphere_radii=torch.tensor([float(r) for r in sphere_radii], **dd), sphere_mask=sphere_mask,
            sphere_mask_flat=sphere_mask.reshape(-1),
            dof_frames_np=dof_frames.cpu().numpy(), dof_axes_np=dof_axes.cpu().numpy(),
            axis_sign_np=None if axis_sign is None else axis_sign.cpu().numpy(),
            cross_index_np=cross_index.cpu().numpy(), cross_sign_np=cross_sign.cpu().numpy(),
            dof_revolute_np=dof_revolute.cpu().numpy(), sphere_frames_np=sphere_frames.cpu().numpy(),
            sphere_local_np=sphere_local_h.cpu().numpy(), sphere_local3_np=local.cpu().numpy(),
            ancestors_np=(anc > 0).cpu().numpy(), tcp_np=np64(tcp).reshape(1, 3), origin_np=np.zeros((1, 3)),
            offsets_np=np64(chain._static_offsets), parents_np=chain._direct_parent_idx.cpu().numpy().astype(np.int64),
            joint_types_np=chain.joint_type_indices.cpu().numpy().astype(np.int64),
            joint_index_np=chain._joint_indices_clamped.cpu().numpy().astype(np.int64), axes_np=np64(chain.axes),
        )

    def frame(self, link: str) -> int:
        """The frame number of ``link``; ``UnknownLinkError`` listing the valid links."""
        return _frame(self.frame_index, link, self.name, self.link_names)

    def require_spheres(self) -> None:
        """``InputError`` where the robot has no collision spheres (sphere tasks and centres need some)."""
        if not len(self.sphere_radii):
            raise InputError(f"robot {self.name!r} has no collision spheres: {self.urdf_name} has no collision "
                             "geometry on the links its joints move; pass collision_spheres= to Robot.from_urdf")

    @staticmethod
    def select(frames: torch.Tensor, index: torch.Tensor, run: tuple[int, int] | None) -> torch.Tensor:
        """frames[index] along dim 0: a view when ``run`` says the index is the range run[0]:run[1]."""
        return frames[run[0] : run[1]] if run is not None else frames.index_select(0, index)


def _frame(frame_index: dict[str, int], link: str, name: str, link_names: list[str]) -> int:
    try:
        return frame_index[link]
    except (KeyError, TypeError):
        raise UnknownLinkError(f"unknown link {link!r} for robot {name!r}; valid links: {link_names}") from None
