"""The world drawn once for every view: robot (URDF meshes or primitives), spheres, obstacles, target, kernels."""

from __future__ import annotations

import logging
import xml.etree.ElementTree as ET
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING, Any, cast

import numpy as np
import numpy.typing as npt
import torch
import viser
import viser.transforms as vtf

from ..geometry import Box, Cylinder, Plane, Sphere, quaternion_to_matrix
from ..robot import Robot
from ..robot.urdf import UrdfFile, UrdfJoint, joint_transform, parse_urdf, read_urdf
from ..sim.scene import Scene

if TYPE_CHECKING:   # annotations only
    import trimesh

    from ..experiments.grasp import GraspSetup
    from ..experiments.reach import ReachSetup
    from ..robot import Kinematics

SPHERE_RGB = (90, 160, 255)
TARGET_RGB = (230, 40, 40)
OBSTACLE_RGB = (60, 60, 66)
PAIR_RGB = (255, 0, 0)

RGB = tuple[int, int, int]


def _rgb255(c: Sequence[float]) -> RGB:
    """0-255 colour of an (r, g, b) in [0, 1]."""
    r, g, b = (int(255 * v) for v in c)
    return r, g, b


def start_server(host: str = "127.0.0.1", port: int = 8080) -> viser.ViserServer:
    """A viser server on host:port (localhost unless asked otherwise), with no network lookups.

    The default environment map is fetched from a CDN by the client; switched off
    so that the page works offline (and logs no failed request).
    """
    # Hydra's logging setup would put every websocket open and close into train.log.
    logging.getLogger("websockets").setLevel(logging.WARNING)
    server = viser.ViserServer(host=host, port=port, verbose=False)
    server.scene.configure_environment_map(hdri=None)
    server.scene.add_light_hemisphere("/sky", sky_color=(255, 255, 255), ground_color=(120, 120, 130), intensity=2.0)
    server.scene.set_up_direction("+z")
    return server


def _wxyz(R: np.ndarray) -> np.ndarray:
    return vtf.SO3.from_matrix(np.asarray(R, dtype=np.float64)).wxyz


def colormap(values: np.ndarray, name: str = "viridis", floor: float = 0.0) -> np.ndarray:
    """(N,3) uint8 colours of values scaled to their own range (constant: the middle colour), from
    ``floor`` to the end of the matplotlib colormap ``name``."""
    from matplotlib import colormaps

    v = np.asarray(values, dtype=np.float64)
    finite = np.isfinite(v)
    lo, hi = (v[finite].min(), v[finite].max()) if finite.any() else (0.0, 1.0)
    t = np.where(finite, (v - lo) / (hi - lo), 0.0) if hi > lo else np.full(v.shape, 0.5)
    return (colormaps[name](floor + (1 - floor) * t)[:, :3] * 255).astype(np.uint8)


# ------------------------------------------------------------------------- URDF visuals

@dataclass
class _Visual:
    origin: np.ndarray          # (4,4) link frame -> visual frame
    kind: str                   # box, cylinder, sphere, mesh
    params: dict[str, Any]
    rgb: RGB


def _vec3(text: str) -> tuple[float, float, float]:
    x, y, z = (float(v) for v in text.split())
    return x, y, z


def _origin(el: ET.Element | None) -> np.ndarray:
    o = el.find("origin") if el is not None else None
    xyz = _vec3(o.get("xyz", "0 0 0")) if o is not None else (0.0, 0.0, 0.0)
    rpy = _vec3(o.get("rpy", "0 0 0")) if o is not None else (0.0, 0.0, 0.0)
    # A fixed joint's transform is the URDF origin convention: reuse the robot's own implementation.
    return joint_transform(UrdfJoint("", "fixed", "", "", xyz, rpy, (1, 0, 0), 0, 0, 0), 0.0).numpy()


def _urdf_visuals(urdf: UrdfFile) -> dict[str, list[_Visual]]:
    """link name -> its <visual> elements (primitives, or meshes as the URDF's URIs resolve)."""
    root = urdf.root
    colours: dict[str, tuple[float, ...]] = {}
    for m in root.findall("material"):
        c = m.find("color")
        if c is not None:
            colours[m.get("name", "")] = tuple(float(v) for v in c.attrib["rgba"].split()[:3])
    out: dict[str, list[_Visual]] = {}
    for link in root.findall("link"):
        for vis in link.findall("visual"):
            geo = vis.find("geometry")
            if geo is None or len(geo) == 0:
                continue
            g = geo[0]
            mat = vis.find("material")
            rgb: tuple[float, ...] = (0.8, 0.8, 0.8)
            if mat is not None:
                c = mat.find("color")
                rgb = tuple(float(v) for v in c.attrib["rgba"].split()[:3]) if c is not None else \
                    colours.get(mat.get("name", ""), rgb)
            params: dict[str, Any]
            if g.tag == "box":
                params = {"size": tuple(float(v) for v in g.attrib["size"].split())}
            elif g.tag == "cylinder":
                params = {"radius": float(g.attrib["radius"]), "length": float(g.attrib["length"])}
            elif g.tag == "sphere":
                params = {"radius": float(g.attrib["radius"])}
            elif g.tag == "mesh":
                name = g.get("filename", "")
                file = urdf.resolve(name)
                if file is None:
                    logging.getLogger(__name__).warning("%s: visual mesh %r not found", urdf.path.name, name)
                    continue
                scale = tuple(float(v) for v in g.get("scale", "1 1 1").split())
                params = {"file": file, "scale": scale}
            else:
                continue
            out.setdefault(link.get("name", ""), []).append(
                _Visual(_origin(vis), g.tag, params, _rgb255(rgb)))
    return out


def _load_mesh(file: Path, scale: tuple[float, ...]) -> trimesh.Trimesh | None:
    """A trimesh of one URDF mesh file, textures flattened to vertex colours (None if unreadable)."""
    import trimesh

    try:
        mesh = cast(trimesh.Trimesh, trimesh.load(str(file), force="mesh"))   # force="mesh": one Trimesh
    except Exception:   # a missing or broken mesh file: draw the rest of the robot
        return None
    if scale != (1.0, 1.0, 1.0):
        mesh.apply_scale(scale)
    if isinstance(mesh.visual, trimesh.visual.TextureVisuals):
        mesh.visual = mesh.visual.to_color()
    return mesh


# ------------------------------------------------------------------------- geometry helpers

def binding_pair(robot: Robot, scene: Scene, centers: torch.Tensor) -> dict[str, Any] | None:
    """The sphere–obstacle pair of smallest clearance for sphere centres (S,3) in the robot root frame.

    Returns {clearance, sphere, link, obstacle, p_sphere, p_obstacle} (points in the world
    frame: the sphere's surface point and the obstacle's closest point), or None without
    spheres or obstacles.
    """
    if not scene.obstacles or centers.numel() == 0:
        return None
    R = quaternion_to_matrix(list(scene.base_orientation)).to(centers)
    c = centers @ R.T + torch.tensor(scene.base_position, dtype=centers.dtype)
    r = robot.sphere_radii.to(c)
    best: tuple[float, int, str] | None = None
    for name, prim in scene.obstacles.items():
        d = prim.signed_distance(c) - r
        i = int(d.argmin())
        if best is None or float(d[i]) < best[0]:
            best = (float(d[i]), i, name)
    assert best is not None   # at least one obstacle (checked above)
    clear, i, name = best
    prim = scene.obstacles[name]
    ci = c[i:i + 1]
    grad = prim.distance_gradient(ci)[0]
    sd = float(prim.signed_distance(ci)[0])
    return {"clearance": clear, "sphere": i, "link": robot.collision_spheres[i].link, "obstacle": name,
            "p_sphere": (c[i] - float(r[i]) * grad).numpy(), "p_obstacle": (c[i] - sd * grad).numpy()}


def kernel_points(setup: ReachSetup | GraspSetup, centers: torch.Tensor) -> np.ndarray | None:
    """(N,3) world positions of RBF kernel centres given in the setup's policy-state coordinates.

    Reach with a projection plane: origin + c_u·u + c_v·v; 3-D reach: the centres
    themselves; grasp (ee x, y[, z]): the missing height is the envelope plane's.
    None where the state is not a position (no way to draw it).
    """
    c = centers.detach().to(torch.float64)
    frame = getattr(setup, "plane_frame", None)
    if frame is not None and c.shape[1] == 2:
        origin, u, v = frame
        return (origin + c[:, :1] * u + c[:, 1:2] * v).numpy()
    if c.shape[1] == 3:
        return c.numpy()
    env = getattr(setup, "envelope_cfg", None)
    if c.shape[1] == 2 and env is not None and env.get("plane_height") is not None:
        return torch.cat([c, torch.full((len(c), 1), float(env.plane_height), dtype=c.dtype)], 1).numpy()
    return None


# ------------------------------------------------------------------------- the world

class WorldView:
    """A robot, its scene's obstacles, objects and target, drawn into ``server``; :meth:`set_q` poses the arm.

    Link visuals come from the robot's URDF (meshes where it has them, the YuMi's
    primitives otherwise); collision spheres are drawn on top (``show_spheres``).
    """

    def __init__(self, server: viser.ViserServer, robot: Robot, scene: Scene, spheres: bool = True) -> None:
        self.server, self.robot, self.scene = server, robot, scene
        s = server.scene
        # 2 mm under z = 0, where tables put their top: no z-fighting with it.
        s.add_grid("/ground", width=2.0, height=2.0, cell_size=0.1, section_size=0.5, position=(0.3, 0.0, -0.002))
        self.base = s.add_frame("/robot", show_axes=False, position=np.array(scene.base_position),
                                wxyz=np.array([scene.base_orientation[3], *scene.base_orientation[:3]]))
        self._link_frames: dict[str, viser.FrameHandle] = {}
        self._offsets: dict[str, tuple[str, np.ndarray]] = {}   # off-chain link -> (chain link, fixed offset)
        self._draw_robot()
        self.spheres = [s.add_icosphere(f"/robot/spheres/{i}", radius=cs.radius, color=SPHERE_RGB, opacity=0.35,
                                        subdivisions=2, visible=spheres)
                        for i, cs in enumerate(robot.collision_spheres)]
        self.obstacles = {name: self._draw_primitive(f"/obstacles/{name}", prim, OBSTACLE_RGB, 1.0)
                          for name, prim in scene.obstacles.items()}
        for name, obj in scene.objects.items():
            for part, prim in obj.world_parts().items():
                self._draw_primitive(f"/objects/{name}/{part}", prim, _rgb255(obj.rgba[:3]), 1.0)
        self.target = None
        if scene.target is not None:
            self.target = s.add_icosphere("/target", radius=0.015, color=TARGET_RGB,
                                          position=scene.target.numpy())
        self.pair = s.add_line_segments("/binding_pair", np.zeros((1, 2, 3)), PAIR_RGB, thickness=0.006,
                                        visible=False)
        # Look at the target (or the hand) from the front right, where the reach and grasp scenes are seen best.
        kin = robot.kinematics(robot.q_home.unsqueeze(0))
        look = scene.target.numpy() if scene.target is not None else kin.ee_position()[0].numpy()
        server.initial_camera.look_at = look
        server.initial_camera.position = look + np.array([0.45, -0.62, 0.28])

    def _draw_robot(self) -> None:
        robot, s = self.robot, self.server.scene
        urdf = read_urdf(robot.urdf_path, getattr(robot, "package_dirs", ()))
        joints, _ = parse_urdf(urdf)
        chain = set(robot.link_names)
        visuals = _urdf_visuals(urdf)
        for link, items in visuals.items():
            host, T = link, np.eye(4)
            while host not in chain:   # off the chain (fingers): fixed to a chain ancestor at the held joint value
                j = joints.get(host)
                if j is None:
                    break
                T = joint_transform(j, robot.off_chain_joint_positions.get(j.name, 0.0)).numpy() @ T
                host = j.parent
            if host not in chain:
                continue   # above the chain's base link or on another branch: not this arm
            frame = self._link_frames.get(host) or s.add_frame(f"/robot/{host}", show_axes=False)
            self._link_frames[host] = frame
            for k, v in enumerate(items):
                M = T @ v.origin
                kw = {"position": M[:3, 3], "wxyz": _wxyz(M[:3, :3])}
                name = f"/robot/{host}/{link}_{k}"
                if v.kind == "box":
                    s.add_box(name, color=v.rgb, dimensions=v.params["size"], **kw)
                elif v.kind == "cylinder":
                    s.add_cylinder(name, radius=v.params["radius"], height=v.params["length"], color=v.rgb, **kw)
                elif v.kind == "sphere":
                    s.add_icosphere(name, radius=v.params["radius"], color=v.rgb, **kw)
                else:
                    mesh = _load_mesh(v.params["file"], v.params["scale"])
                    if mesh is not None:
                        s.add_mesh_trimesh(name, mesh, **kw)

    def _draw_primitive(self, name: str, prim: object, rgb: RGB, opacity: float
                        ) -> viser.SceneNodeHandle | None:
        s = self.server.scene
        if isinstance(prim, Box):   # no shadows: a big table shows shadow acne in software WebGL
            assert prim.rotation is not None   # Box.__post_init__ sets it
            return s.add_box(name, color=rgb, dimensions=(2 * prim.half_extents).numpy(), opacity=opacity,
                             position=prim.center.numpy(), wxyz=_wxyz(prim.rotation.numpy()),
                             cast_shadow=False, receive_shadow=False)
        if isinstance(prim, Sphere):
            return s.add_icosphere(name, radius=float(prim.radius), color=rgb, opacity=opacity,
                                   position=prim.center.numpy())
        if isinstance(prim, Plane):   # unbounded: a thin 2 m square around the point nearest the origin
            n = prim.normal.numpy()
            return s.add_box(name, color=rgb, dimensions=(2.0, 2.0, 0.002), opacity=0.3,
                             position=n * float(prim.offset), wxyz=_rotation_to(n))
        if isinstance(prim, Cylinder):   # unbounded: 2 m of it
            a = prim.axis.numpy()
            return s.add_cylinder(name, radius=float(prim.radius), height=2.0, color=rgb, opacity=0.3,
                                  position=prim.point.numpy(), wxyz=_rotation_to(a))
        return None

    def set_q(self, q: npt.ArrayLike | None, kin: Kinematics | None = None) -> torch.Tensor:
        """Pose the arm at q (n,) (or at ``kin``, its FK, batch of one); returns the sphere centres (S,3)
        in the robot root frame."""
        if kin is None:
            kin = self.robot.kinematics(torch.as_tensor(np.asarray(q), dtype=torch.float64).reshape(1, -1))
        with self.server.atomic():
            for link, frame in self._link_frames.items():
                T = kin.transform(link)[0].numpy()
                frame.position, frame.wxyz = T[:3, 3], _wxyz(T[:3, :3])
            centers = kin.sphere_centers()[0] if self.robot.collision_spheres else torch.zeros(0, 3)
            for h, c in zip(self.spheres, centers.numpy(), strict=True):   # one handle per sphere
                h.position = c
        return centers

    def show_spheres(self, on: bool) -> None:
        for h in self.spheres:
            h.visible = on

    def show_pair(self, pair: dict[str, Any] | None) -> None:
        """Draw the binding clearance pair (from :func:`binding_pair`), or hide it."""
        if pair is None:
            self.pair.visible = False
            return
        self.pair.points = np.stack([pair["p_sphere"], pair["p_obstacle"]])[None]
        self.pair.visible = True

    def draw_kernels(self, points: np.ndarray | None, weights: np.ndarray | None) -> None:
        """RBF kernel centres as points coloured by the norm of their weights."""
        if points is None:
            return
        w = np.zeros(len(points)) if weights is None else np.linalg.norm(weights.reshape(len(points), -1), axis=1)
        # Yellow (no weight) to red (the largest): apart from the traces' viridis colours.
        self.kernels = self.server.scene.add_point_cloud("/kernels", points.astype(np.float32),
                                                         colormap(w, "YlOrRd", 0.25),
                                                         point_size=0.009, point_shape="circle")


def _rotation_to(z: np.ndarray) -> np.ndarray:
    """wxyz of a rotation taking +z onto the direction z."""
    z = z / np.linalg.norm(z)
    helper = np.array([1.0, 0, 0]) if abs(z[0]) < 0.9 else np.array([0, 1.0, 0])
    x = np.cross(helper, z)
    x /= np.linalg.norm(x)
    return _wxyz(np.stack([x, np.cross(z, x), z], axis=1))
