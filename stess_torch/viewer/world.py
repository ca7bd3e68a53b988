"""The world drawn for every view: robot (URDF meshes or primitives), spheres, obstacles, target, kernels,
the grasp envelope; into the whole server or into one browser tab (a viser client)."""

from __future__ import annotations

import logging
from collections.abc import Sequence
from typing import TYPE_CHECKING, Any

import numpy as np
import numpy.typing as npt
import torch
import viser
import viser.transforms as vtf

from ..geometry import Box, Cylinder, Plane, Sphere
from ..robot import Robot
from ..robot.urdf import joint_transform, parse_urdf, read_urdf
from ..sim.scene import Scene
from .colors import kernel_colours
from .measures import arm_points, camera_pose, scene_bounds
from .visuals import RGB, load_mesh, rgb255, urdf_visuals

if TYPE_CHECKING:   # annotations only
    from ..robot import Kinematics

SPHERE_RGB = (90, 160, 255)
TARGET_RGB = (230, 40, 40)
OBSTACLE_RGB = (60, 60, 66)
PAIR_RGB = (255, 0, 0)
# The grasp envelope: outer cylinder (the roll-out's), inner one (the close-in), the plane(s), the principal axis.
OUTER_RGB, INNER_RGB, PLANE_RGB, AXIS_RGB = (0, 190, 210), (200, 60, 220), (70, 200, 110), (255, 0, 160)

# A server (drawn in every tab) or one client (its tab only): both have .scene and .atomic().
Target = viser.ViserServer | viser.ClientHandle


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


def frame_camera(server: viser.ViserServer, robot: Robot, scene: Scene, q: np.ndarray | None = None,
                 points: Sequence[np.ndarray] = ()) -> None:
    """Start every tab's camera framing the arm along configurations q (N,n) (default: at home), the
    obstacles, objects and target, and ``points`` (traces, kernels)."""
    arm = arm_points(robot, scene, robot.q_home.numpy()[None] if q is None or not np.size(q) else q)
    lo, hi = scene_bounds(scene, [*points, arm])
    cam = server.initial_camera
    cam.position, cam.look_at = camera_pose(lo, hi, cam.fov)


def _wxyz(R: np.ndarray) -> np.ndarray:
    return vtf.SO3.from_matrix(np.asarray(R, dtype=np.float64)).wxyz


def _circle(centre: np.ndarray, radius: float, z: float, n: int = 72) -> np.ndarray:
    """(n,2,3) segments of a horizontal circle."""
    a = np.linspace(0, 2 * np.pi, n + 1)
    p = np.stack([centre[0] + radius * np.cos(a), centre[1] + radius * np.sin(a), np.full(n + 1, z)], 1)
    return np.stack([p[:-1], p[1:]], 1).astype(np.float32)


class WorldView:
    """A robot, its scene's obstacles, objects and target, drawn into ``server``; :meth:`set_q` poses the arm.

    Link visuals come from the robot's URDF (meshes where it has them, the YuMi's
    primitives otherwise); collision spheres are drawn on top (``show_spheres``).
    """

    def __init__(self, target: Target, robot: Robot, scene: Scene, spheres: bool = True) -> None:
        self.server, self.robot, self.scene = target, robot, scene
        s = target.scene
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
                self._draw_primitive(f"/objects/{name}/{part}", prim, rgb255(obj.rgba[:3]), 1.0)
        self.target = None
        if scene.target is not None:
            self.target = s.add_icosphere("/target", radius=0.015, color=TARGET_RGB,
                                          position=scene.target.numpy())
        self.pair = s.add_line_segments("/binding_pair", np.zeros((1, 2, 3)), PAIR_RGB, thickness=0.006,
                                        visible=False)
        self.kernels: viser.PointCloudHandle | None = None
        self.envelope: list[viser.SceneNodeHandle] = []

    def _draw_robot(self) -> None:
        robot, s = self.robot, self.server.scene
        urdf = read_urdf(robot.urdf_path, getattr(robot, "package_dirs", ()))
        joints, _ = parse_urdf(urdf)
        chain = set(robot.link_names)
        visuals = urdf_visuals(urdf)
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
                    mesh = load_mesh(v.params["file"], v.params["scale"])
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
        self.kernels = self.server.scene.add_point_cloud("/kernels", points.astype(np.float32),
                                                         kernel_colours(w),
                                                         point_size=0.009, point_shape="circle")

    def draw_envelope(self, envelope: dict[str, Any]) -> None:
        """The grasp envelope of scene.json's ``grasp_envelope``: the outer and inner cylinders (translucent,
        outlined at the plane heights), the plane(s) the gripper point keeps to, the object's principal axis."""
        s = self.server.scene
        c = np.asarray(envelope["axis_point"], dtype=np.float64)
        lo, hi = (float(h) for h in envelope.get("heights", (c[2], c[2])))
        top = max(hi + 0.05, 0.1)   # the cylinders from the table up past the highest plane
        h: list[viser.SceneNodeHandle] = []
        for key, rgb in (("outer_radius", OUTER_RGB), ("inner_radius", INNER_RGB)):
            r = float(envelope[key])
            h.append(s.add_cylinder(f"/envelope/{key}", radius=r, height=top, color=rgb, opacity=0.18,
                                    position=(c[0], c[1], top / 2), cast_shadow=False, receive_shadow=False))
            rings = np.concatenate([_circle(c, r, z) for z in sorted({lo, hi})])
            h.append(s.add_line_segments(f"/envelope/{key}_rings", rings, rgb, thickness=0.004))
        for k, z in enumerate(sorted({lo, hi})):
            r = 1.6 * float(envelope["outer_radius"])
            h.append(s.add_cylinder(f"/envelope/plane_{k}", radius=r, height=0.001, color=PLANE_RGB, opacity=0.3,
                                    position=(c[0], c[1], z), cast_shadow=False, receive_shadow=False))
        ax = envelope.get("principal_axis")
        if ax is not None:
            p, d = np.asarray(ax["point"], dtype=np.float64), np.asarray(ax["direction"], dtype=np.float64)
            seg = np.stack([p - 0.12 * d, p + 0.12 * d])[None].astype(np.float32)
            h.append(s.add_line_segments("/envelope/principal_axis", seg, AXIS_RGB, thickness=0.006))
        self.envelope = h

    def show_envelope(self, on: bool) -> None:
        for handle in self.envelope:
            handle.visible = on

    def show_kernels(self, on: bool) -> None:
        if self.kernels is not None:
            self.kernels.visible = on


def _rotation_to(z: np.ndarray) -> np.ndarray:
    """wxyz of a rotation taking +z onto the direction z."""
    z = z / np.linalg.norm(z)
    helper = np.array([1.0, 0, 0]) if abs(z[0]) < 0.9 else np.array([0, 1.0, 0])
    x = np.cross(helper, z)
    x /= np.linalg.norm(x)
    return _wxyz(np.stack([x, np.cross(z, x), z], axis=1))
