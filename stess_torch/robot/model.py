"""Robot model: URDF -> pytorch-kinematics serial chain, batched FK, point and axis Jacobians.

One control step asks for the frames of many links, the Jacobians of every
collision sphere and of the end effector. ``Robot.kinematics(q)`` runs a single
batched forward-kinematics pass (all link frames at once); every Jacobian is then
assembled from those frames with a few batched tensor ops (geometric Jacobian:
column j of a point p on link L is ``z_j x (p - o_j)`` for a revolute joint j that
moves L, ``z_j`` for a prismatic one, zero otherwise). Everything that does not
depend on q (which joint moves which link, sphere centres and their links) is
stacked once, in the robot's ``ChainTables`` (``robot.tables``, kinematics/tables.py),
which every kinematics back-end takes.

World frame = the chain's root frame (the URDF root unless ``base_link`` is given).
"""

from __future__ import annotations

import copy
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Literal

import pytorch_kinematics as pk
import torch

from .._extensions import available
from ..errors import InputError, UnknownLinkError
from .collision import CollisionSphere, SphereSpec, chain_spheres, moved_link_spheres, static_link_spheres
from .kinematics import (
    ChainTables,
    CompiledChain,
    CompiledKinematics,
    FramesSource,
    Kinematics,
    PinocchioChain,
    pinocchio_available,
)
from .kinematics.compiled_chain import CHAIN_EXTENSION
from .kinematics.compiled_chain import load_extension as _chain_extension
from .kinematics.torch_kinematics import ROWS_EXTENSION
from .known import KNOWN_ROBOTS
from .spheres import FitOptions
from .urdf import attribute, build_chain_quietly, parse_urdf, read_urdf, use_exact_offsets

__all__ = ["CollisionSphere", "Robot"]


class Robot:
    """A serial arm: joint order, limits, home pose, collision spheres, and batched kinematics.

    Build with :meth:`Robot.load` (known robots) or :meth:`Robot.from_urdf`. Tensors
    are float64 on the CPU unless :meth:`to` says otherwise.
    """

    def __init__(self, *, name: str, urdf_path: Path, chain: pk.SerialChain, ee_link: str,
                 tcp_offset: torch.Tensor, q_lower: torch.Tensor, q_upper: torch.Tensor,
                 qd_max: torch.Tensor, q_home: torch.Tensor, collision_spheres: list[CollisionSphere],
                 off_chain_joint_positions: Mapping[str, float] | None = None,
                 static_spheres: list[CollisionSphere] | None = None, sphere_fit: FitOptions | None = None,
                 home_given: bool = True, package_dirs: Sequence[str | Path] = ()) -> None:
        self.name = name
        # False: q_home is only the middle of the limits, nobody chose it; an experiment may then choose
        # its own start (experiments/start.py), and scene.json records no q_home to rebuild.
        self.home_given = bool(home_given)
        # Where the URDF's package:// URIs were looked up (read_urdf): a rebuild needs them too.
        self.package_dirs: tuple[Path, ...] = tuple(Path(d) for d in package_dirs)
        # The options the spheres were fitted with (None: given, not fitted): scene.json records them
        # so that a replay of a robot built from any URDF fits the same spheres.
        self.sphere_fit = sphere_fit
        # Joints off the chain (fingers) held at these values: where the collision spheres were placed,
        # and where a simulator holds them (scene.json records them for a replay).
        self.off_chain_joint_positions: dict[str, float] = {str(k): float(v) for k, v in
                                                             (off_chain_joint_positions or {}).items()}
        self.urdf_path = Path(urdf_path).resolve()
        self.dtype: torch.dtype = chain.dtype
        self.device = torch.device(chain.device)
        dtype, device = self.dtype, self.device
        self.ee_link = ee_link
        self.q_lower, self.q_upper = q_lower.to(dtype=dtype, device=device), q_upper.to(dtype=dtype, device=device)
        self.qd_max, self.q_home = qd_max.to(dtype=dtype, device=device), q_home.to(dtype=dtype, device=device)
        self.collision_spheres = [CollisionSphere(s.link, s.center.to(dtype=dtype, device=device), float(s.radius))
                                  for s in collision_spheres]
        # Spheres on the links no joint moves (the base, YuMi's body): obstacles for self-collision only.
        self.static_spheres = [CollisionSphere(s.link, s.center.to(dtype=dtype, device=device), float(s.radius))
                               for s in (static_spheres or [])]
        S = self.collision_spheres
        # What the kinematics back-ends need, built once: they take these tables, never the robot.
        self.tables = ChainTables.build(
            chain, ee_link=ee_link, tcp_offset=tcp_offset, sphere_links=[s.link for s in S],
            sphere_centers=torch.stack([s.center for s in S]) if S else torch.zeros(0, 3, dtype=dtype, device=device),
            sphere_radii=[s.radius for s in S], name=name, urdf_name=self.urdf_path.name)
        t = self.tables
        self.joint_names: list[str] = list(t.joint_names)   # q order
        self.n_dof = t.n_dof
        self.link_names: list[str] = list(t.link_names)     # chain order, root -> end link
        self.tcp_offset = t.tcp_offset                       # (3,) in ee_link's frame
        self.sphere_radii = t.sphere_radii                   # (S,) of collision_spheres, in that order
        # the fastest available by default (use_kinematics below); "torch" is the reference
        self._kinematics_mode = "torch"
        # the PinocchioChain, built on first use (False: not installed)
        self._pinocchio: PinocchioChain | Literal[False] | None = None
        # "compiled": the CompiledChain (C++ FK), built on first use
        self._compiled_chain: CompiledChain | None = None
        # the largest batch on the compiled chain: None, every batch ("compiled": our chain is faster than
        # pytorch-kinematics at any B), or 8 ("auto": the break-even with Pinocchio is ~12-16)
        self.pinocchio_max_batch: int | None = None
        self.compiled_rows = False        # on CPU float64 frames without gradients, the C++ rows (Kinematics)
        self.use_kinematics()

    @property
    def chain(self) -> pk.SerialChain:
        """The pytorch-kinematics chain (``tables.chain``)."""
        return self.tables.chain

    # ---- construction --------------------------------------------------------------------

    @classmethod
    def from_urdf(cls, path: str | Path, end_link: str, base_link: str | None = None,
                  tcp_offset: Sequence[float] | torch.Tensor = (0.0, 0.0, 0.0), *,
                  name: str | None = None, q_home: Sequence[float] | torch.Tensor | None = None,
                  collision_spheres: SphereSpec | None = None,
                  off_chain_joint_positions: Mapping[str, float] | None = None,
                  sphere_fit: FitOptions | None = None, package_dirs: Sequence[str | Path] = (),
                  dtype: torch.dtype = torch.float64, device: str | torch.device | None = None) -> Robot:
        """The serial chain ``base_link`` (default: URDF root) -> ``end_link`` of a URDF.

        Joints off that chain (fingers, other branches) are not part of q.
        ``collision_spheres``: ``None`` takes the URDF's ``<sphere>`` collisions as
        they are and fits spheres (``stess_torch.robot.spheres``, options ``sphere_fit``) to
        every other collision geometry (meshes, boxes, cylinders) of the links the
        joints move; links that no joint moves (the base) get none, and links without
        collision geometry (tool frames) none either. Or give ``{link: [(center,
        radius), ...]}`` or a list of :class:`CollisionSphere`, which is used instead.
        Spheres on links off the chain are carried onto their nearest chain ancestor,
        with the off-chain joints at ``off_chain_joint_positions`` (default 0).
        ``q_home`` defaults to the middle of the joint limits (``home_given`` False).
        ``package_dirs``: folders to find ``package://`` mesh URIs in (``urdf.read_urdf``).
        A file that cannot be parsed is a ``UrdfError`` naming it.
        """
        path = Path(path).resolve()
        if not path.is_file():
            raise InputError(f"URDF not found: {path}")
        urdf = read_urdf(path, package_dirs)
        joints, urdf_spheres = parse_urdf(urdf)   # first: its errors name the joint, pytorch-kinematics' do not
        full = build_chain_quietly(urdf)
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
        if not chain.get_joint_parameter_names():
            root_link = min(chain.frame_to_idx, key=chain.frame_to_idx.get)
            raise InputError(f"{path.name}: no movable joint between base link {base_link or root_link!r} and "
                             f"end link {end_link!r}: the chain has no degrees of freedom")

        use_exact_offsets(chain, joints)
        names = chain.get_joint_parameter_names()
        by_name = {j.name: j for j in joints.values()}
        lower = torch.tensor([by_name[n].lower for n in names], dtype=torch.float64)
        upper = torch.tensor([by_name[n].upper for n in names], dtype=torch.float64)
        qd_max = torch.tensor([by_name[n].velocity for n in names], dtype=torch.float64)

        home_given = q_home is not None
        if q_home is None:
            bounded = torch.isfinite(lower) & torch.isfinite(upper)
            q_home = torch.where(bounded, (lower + upper) / 2, torch.zeros_like(lower))
        q_home = torch.as_tensor(q_home, dtype=torch.float64).reshape(-1)
        if q_home.shape != (len(names),):
            raise InputError(f"q_home: expected shape ({len(names)},), got shape {tuple(q_home.shape)}")
        if ((q_home < lower) | (q_home > upper)).any():
            bad = [n for n, v, lo, hi in zip(names, q_home, lower, upper, strict=True) if not lo <= v <= hi]
            raise InputError(f"q_home is outside the joint limits of {path.name} at {bad}")

        tcp = torch.as_tensor(tcp_offset, dtype=torch.float64)
        if tcp.shape != (3,):
            raise InputError(f"tcp_offset: expected shape (3,), got shape {tuple(tcp.shape)}")

        static = chain_spheres(static_link_spheres(urdf, chain, joints, sphere_fit or FitOptions()),
                                chain_links, joints, off_chain_joint_positions or {}, path.name)
        if collision_spheres is None:
            fitted = moved_link_spheres(urdf, chain, joints, sphere_fit or FitOptions())
            order = [attribute(lk, "name", path.name) for lk in urdf.links()]
            collision_spheres = {lk: urdf_spheres.get(lk, []) + fitted.get(lk, []) for lk in order
                                 if urdf_spheres.get(lk) or fitted.get(lk)}
        spheres = chain_spheres(collision_spheres, chain_links, joints, off_chain_joint_positions or {}, path.name)

        return cls(name=name or urdf.name, urdf_path=path, chain=chain,
                   ee_link=end_link, tcp_offset=tcp, q_lower=lower, q_upper=upper, qd_max=qd_max,
                   q_home=q_home, collision_spheres=spheres, off_chain_joint_positions=off_chain_joint_positions,
                   static_spheres=static, sphere_fit=sphere_fit or FitOptions(), home_given=home_given,
                   package_dirs=urdf.package_dirs)

    @classmethod
    def load(cls, name: str, dtype: torch.dtype = torch.float64, device: str | torch.device | None = None) -> Robot:
        """One of the known robots (``KNOWN_ROBOTS``): "yumi_right", "panda", "iiwa"."""
        if name not in KNOWN_ROBOTS:
            raise InputError(f"unknown robot {name!r}; known robots: {sorted(KNOWN_ROBOTS)}")
        spec = KNOWN_ROBOTS[name]
        return cls.from_urdf(spec["urdf"](), spec["end_link"], spec.get("base_link"), spec.get("tcp_offset", (0, 0, 0)),
                             name=name, q_home=spec["q_home"], collision_spheres=spec.get("collision_spheres"),
                             off_chain_joint_positions=spec.get("off_chain_joint_positions"),
                             dtype=dtype, device=device)

    def to(self, device: str | torch.device | None = None, dtype: torch.dtype | None = None) -> Robot:
        """A copy of this robot with its chain and tensors on ``device`` / in ``dtype``."""
        chain = copy.deepcopy(self.tables.chain).to(dtype=dtype or self.dtype,
                                              device=torch.device(device) if device is not None else self.device)
        copied = Robot(name=self.name, urdf_path=self.urdf_path, chain=chain, ee_link=self.ee_link,
                       tcp_offset=self.tcp_offset, q_lower=self.q_lower, q_upper=self.q_upper,
                       qd_max=self.qd_max, q_home=self.q_home, collision_spheres=self.collision_spheres,
                       off_chain_joint_positions=self.off_chain_joint_positions,
                       static_spheres=self.static_spheres, sphere_fit=self.sphere_fit,
                       home_given=self.home_given, package_dirs=self.package_dirs)
        return copied.use_kinematics(*self._kinematics_args())

    def _kinematics_args(self) -> tuple[str, int | None, bool]:
        # "pinocchio" on a robot moved off the CPU/float64 raises there: the request cannot be met
        return self._kinematics_mode, self.pinocchio_max_batch, self.compiled_rows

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

    def static_centers(self) -> torch.Tensor:
        """(T,3) world centres of ``static_spheres`` (they do not depend on q)."""
        if not self.static_spheres:
            return torch.zeros(0, 3, dtype=self.dtype, device=self.device)
        kin = self.kinematics(self.q_home)
        return torch.stack([kin.position(s.link, s.center) for s in self.static_spheres])

    @property
    def static_radii(self) -> torch.Tensor:
        return torch.tensor([s.radius for s in self.static_spheres], dtype=self.dtype, device=self.device)

    KINEMATICS_MODES = ("fastest", "auto", "torch", "pinocchio", "compiled")

    @property
    def kinematics_mode(self) -> str:
        """"torch", "auto", "pinocchio" or "compiled" (``use_kinematics``; "fastest" is one of these once set)."""
        return self._kinematics_mode

    def use_kinematics(self, mode: str = "fastest", max_batch: int | None = None,
                       compiled_rows: bool | str = "auto") -> Robot:
        """Which FK ``kinematics(q)`` runs (returns self).

        "fastest" (a robot's default): "compiled" where its extension is built, else "torch" (said once, in
        one logging warning; ``_extensions.available``); ``kinematics_mode`` then says which.
        "torch": pytorch-kinematics always (batched, differentiable, any device): the reference path.
        "auto": Pinocchio (kinematics/pinocchio_chain.py) for batches of at most ``max_batch`` (default 8) on the
        CPU in float64 when q needs no gradient and Pinocchio is installed, else pytorch-kinematics;
        the two agree to ~1e-15. "pinocchio": Pinocchio for every call, any batch size; raises
        ``InputError`` here when it cannot be had (not installed, not CPU float64) and in
        ``kinematics`` for a q that requires grad. "compiled": as "auto", with our C++ chain
        (kinematics/compiled_chain.py, ``_chain.cpp``: the frames of the whole batch in one call) in place
        of Pinocchio, for every batch unless ``max_batch`` is given (it beats pytorch-kinematics at B = 1024
        too, docs/scale.md); it needs that extension built and raises ``InputError`` here, saying how to
        build it, when it is not (no silent fallback); the two agree to ~1e-16.

        ``compiled_rows`` ("auto", the default: True with "fastest" where its extension is built, else False;
        True; False): wherever the frames are CPU float64
        and carry no gradient (Pinocchio's
        always; pytorch-kinematics' in any mode when q needs no gradient, ``Kinematics.compiled_rows``),
        the end-effector, point and axis vectors and Jacobians and the tasks that have a C++ version
        of their rows (``SphereClearance``) are computed from those frames in C++
        (kinematics/_clearance.cpp), equal to the torch results to rounding (not bit for bit); a step that
        needs gradients, or runs on a GPU or in float32, gets the torch path unchanged.
        """
        if mode not in self.KINEMATICS_MODES:
            raise InputError(f"kinematics: unknown mode {mode!r}; expected one of {list(self.KINEMATICS_MODES)}")
        if max_batch is not None and (isinstance(max_batch, bool) or not isinstance(max_batch, int) or max_batch < 1):
            raise InputError(f"kinematics: max_batch must be an integer >= 1 or null, got {max_batch!r}")
        fastest = mode == "fastest"
        if fastest:
            mode = "compiled" if available(CHAIN_EXTENSION) else "torch"
        if max_batch is None and mode in ("auto", "pinocchio"):
            max_batch = 8
        if compiled_rows == "auto":   # a mode named explicitly keeps the torch rows unless they are asked for
            compiled_rows = fastest and available(ROWS_EXTENSION)
        if not isinstance(compiled_rows, bool):
            raise InputError(f"kinematics: compiled_rows must be true, false or 'auto', got {compiled_rows!r}")
        chain: PinocchioChain | None = None
        if mode == "pinocchio":
            if not self._plain:
                raise InputError(f"kinematics='pinocchio' runs on the CPU in float64; robot {self.name!r} is "
                                 f"{self.dtype} on {self.device}: use 'auto' or 'torch'")
            chain = PinocchioChain(self.tables)   # raises InputError when Pinocchio is not installed
        elif mode == "compiled":
            _chain_extension()                # fail fast: InputError saying how to build it
        self._kinematics_mode = mode
        self._pinocchio = chain
        self.pinocchio_max_batch = max_batch   # read in "auto" and "compiled" modes only
        self.compiled_rows = compiled_rows     # read by Kinematics.__init__
        return self

    def kinematics(self, q: torch.Tensor | Sequence[float] | Sequence[Sequence[float]]) -> Kinematics:
        """One batched FK pass at q (B,n) or (n,); returns the frames and their Jacobians."""
        q = torch.as_tensor(q)
        if q.ndim not in (1, 2) or q.shape[-1] != self.n_dof:
            raise InputError(f"q: expected shape ({self.n_dof},) or (B, {self.n_dof}) for the joints "
                             f"{self.joint_names}, got shape {tuple(q.shape)}")
        batched = q.ndim == 2
        if q.dtype is not self.dtype or q.device != self.device:   # .to() would return q itself
            q = q.to(dtype=self.dtype, device=self.device)
        q2 = q if batched else q.unsqueeze(0)
        mode = self._kinematics_mode
        if mode != "torch":
            grad = q2.requires_grad and torch.is_grad_enabled()
            if mode == "pinocchio":
                if grad:
                    raise InputError("kinematics='pinocchio' has no gradients, and q requires grad: "
                                     "use 'auto' (pytorch-kinematics where gradients are needed) or 'torch'")
                if not self._pinocchio:   # unpickled: build it again (it was there when asked for)
                    self._pinocchio = PinocchioChain(self.tables)
                return CompiledKinematics(self.tables, q2, batched, self._pinocchio, self.compiled_rows)
            if not grad and (self.pinocchio_max_batch is None or q2.shape[0] <= self.pinocchio_max_batch):
                chain = self._small_batch_chain(mode)
                if chain:
                    return CompiledKinematics(self.tables, q2, batched, chain, self.compiled_rows)
        t = self.tables
        return Kinematics(t, q2, t.chain.forward_kinematics_tensor(q2), batched, self.compiled_rows)

    @property
    def _plain(self) -> bool:
        return self.device.type == "cpu" and self.dtype == torch.float64

    def _small_batch_chain(self, mode: str) -> FramesSource | None:
        """The compiled chain "auto" / "compiled" use for a small batch, or None where there is none (not
        CPU float64; "auto" without Pinocchio). Built on first use (and after unpickling), so a robot
        that never runs small batches never imports Pinocchio ("auto": False, once, when it is not
        installed, logged at debug level)."""
        if not self._plain:
            return None
        if mode == "compiled":
            if self._compiled_chain is None:
                self._compiled_chain = CompiledChain(self.tables)
            return self._compiled_chain
        if self._pinocchio is None:
            self._pinocchio = PinocchioChain(self.tables) if pinocchio_available() else False
        return self._pinocchio or None

    def __getstate__(self) -> dict[str, object]:
        # Pinocchio's model and the C++ chain are rebuilt where the robot is unpickled (worker processes)
        state = self.__dict__.copy()
        state["_pinocchio"] = None
        state["_compiled_chain"] = None
        return state

    def __repr__(self) -> str:
        return (f"Robot({self.name!r}, n_dof={self.n_dof}, ee_link={self.ee_link!r}, "
                f"spheres={len(self.collision_spheres)}, dtype={self.dtype}, device={self.device})")
