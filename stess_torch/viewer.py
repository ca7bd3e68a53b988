"""Browser views of a robot, its scene and its roll-outs, drawn with viser (the ``viewer`` extra).

The only module of the package that imports viser: everything else stays
importable without it (``tests/test_viewer.py`` checks). Three views share one
drawing of the world (:class:`WorldView`):

- :class:`RunView`, a finished run directory (``stess-view RUN_DIR``): roll-out
  traces coloured by return, a roll-out slider, play/pause over time, the
  binding clearance pair and each level's slack at the current step;
- :class:`LiveView`, a training run (``train.py view=true``): a ``TrialRunner``
  observer that shows the newest roll-out of each trial;
- :func:`serve_demo`, the demo hierarchy with draggable target and obstacle.

viser's web server sends its own bundled client page and nothing from disk
besides it; the run's data reach the browser only as scene messages over its
websocket, so no file of the run directory (or elsewhere) is served.
"""

from __future__ import annotations

import logging
import math
import threading
import time
import xml.etree.ElementTree as ET
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import torch
import viser
import viser.transforms as vtf

from .geometry import Box, Cylinder, Plane, Sphere, quaternion_to_matrix
from .robot import Robot
from .sim.scene import Scene
from .urdf import UrdfJoint, joint_transform, parse_urdf

__all__ = [
    "DemoLoop",
    "LiveView",
    "RunView",
    "WorldView",
    "binding_pair",
    "kernel_points",
    "level_slacks",
    "serve_demo",
    "start_server",
]

SPHERE_RGB = (90, 160, 255)
TARGET_RGB = (230, 40, 40)
OBSTACLE_RGB = (60, 60, 66)
PAIR_RGB = (255, 0, 0)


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


def _colormap(values: np.ndarray, name: str = "viridis", floor: float = 0.0) -> np.ndarray:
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
    params: dict
    rgb: tuple


def _origin(el) -> np.ndarray:
    o = el.find("origin") if el is not None else None
    xyz = tuple(float(v) for v in o.get("xyz", "0 0 0").split()) if o is not None else (0.0, 0.0, 0.0)
    rpy = tuple(float(v) for v in o.get("rpy", "0 0 0").split()) if o is not None else (0.0, 0.0, 0.0)
    # A fixed joint's transform is the URDF origin convention: reuse the robot's own implementation.
    return joint_transform(UrdfJoint("", "fixed", "", "", xyz, rpy, (1, 0, 0), 0, 0, 0), 0.0).numpy()


def _urdf_visuals(path: Path) -> dict[str, list[_Visual]]:
    """link name -> its <visual> elements (primitives, or meshes resolved next to the URDF)."""
    root = ET.fromstring(Path(path).read_text())
    colours = {}
    for m in root.findall("material"):
        c = m.find("color")
        if c is not None:
            colours[m.get("name")] = tuple(float(v) for v in c.get("rgba").split()[:3])
    out: dict[str, list[_Visual]] = {}
    for link in root.findall("link"):
        for vis in link.findall("visual"):
            geo = vis.find("geometry")
            if geo is None or len(geo) == 0:
                continue
            g = geo[0]
            mat = vis.find("material")
            rgb = (0.8, 0.8, 0.8)
            if mat is not None:
                c = mat.find("color")
                rgb = tuple(float(v) for v in c.get("rgba").split()[:3]) if c is not None else \
                    colours.get(mat.get("name"), rgb)
            if g.tag == "box":
                params = {"size": tuple(float(v) for v in g.get("size").split())}
            elif g.tag == "cylinder":
                params = {"radius": float(g.get("radius")), "length": float(g.get("length"))}
            elif g.tag == "sphere":
                params = {"radius": float(g.get("radius"))}
            elif g.tag == "mesh":
                name = g.get("filename", "")
                rel = name.split("://", 1)[1] if "://" in name else name
                scale = tuple(float(v) for v in g.get("scale", "1 1 1").split())
                params = {"file": Path(path).parent / rel, "scale": scale}
            else:
                continue
            out.setdefault(link.get("name"), []).append(
                _Visual(_origin(vis), g.tag, params, tuple(int(255 * c) for c in rgb)))
    return out


def _load_mesh(file: Path, scale: tuple):
    """A trimesh of one URDF mesh file, textures flattened to vertex colours (None if unreadable)."""
    import trimesh

    try:
        mesh = trimesh.load(str(file), force="mesh")
    except Exception:   # a missing or broken mesh file: draw the rest of the robot
        return None
    if scale != (1.0, 1.0, 1.0):
        mesh.apply_scale(scale)
    if isinstance(mesh.visual, trimesh.visual.TextureVisuals):
        mesh.visual = mesh.visual.to_color()
    return mesh


# ------------------------------------------------------------------------- geometry helpers

def binding_pair(robot: Robot, scene: Scene, centers: torch.Tensor) -> dict | None:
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
    best = None
    for name, prim in scene.obstacles.items():
        d = prim.signed_distance(c) - r
        i = int(d.argmin())
        if best is None or float(d[i]) < best[0]:
            best = (float(d[i]), i, name)
    clear, i, name = best
    prim = scene.obstacles[name]
    ci = c[i:i + 1]
    grad = prim.distance_gradient(ci)[0]
    sd = float(prim.signed_distance(ci)[0])
    return {"clearance": clear, "sphere": i, "link": robot.collision_spheres[i].link, "obstacle": name,
            "p_sphere": (c[i] - float(r[i]) * grad).numpy(), "p_obstacle": (c[i] - sd * grad).numpy()}


def kernel_points(setup, centers: torch.Tensor) -> np.ndarray | None:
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

    def __init__(self, server: viser.ViserServer, robot: Robot, scene: Scene, spheres: bool = True):
        self.server, self.robot, self.scene = server, robot, scene
        s = server.scene
        # 2 mm under z = 0, where tables put their top: no z-fighting with it.
        s.add_grid("/ground", width=2.0, height=2.0, cell_size=0.1, section_size=0.5, position=(0.3, 0.0, -0.002))
        self.base = s.add_frame("/robot", show_axes=False, position=np.array(scene.base_position),
                                wxyz=np.array([scene.base_orientation[3], *scene.base_orientation[:3]]))
        self._link_frames: dict[str, object] = {}
        self._offsets: dict[str, tuple[str, np.ndarray]] = {}   # off-chain link -> (chain link, fixed offset)
        self._draw_robot()
        self.spheres = [s.add_icosphere(f"/robot/spheres/{i}", radius=cs.radius, color=SPHERE_RGB, opacity=0.35,
                                        subdivisions=2, visible=spheres)
                        for i, cs in enumerate(robot.collision_spheres)]
        self.obstacles = {name: self._draw_primitive(f"/obstacles/{name}", prim, OBSTACLE_RGB, 1.0)
                          for name, prim in scene.obstacles.items()}
        for name, obj in scene.objects.items():
            for part, prim in obj.world_parts().items():
                self._draw_primitive(f"/objects/{name}/{part}", prim, tuple(int(255 * c) for c in obj.rgba[:3]), 1.0)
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
        joints, _ = parse_urdf(robot.urdf_path.read_text())
        chain = set(robot.link_names)
        visuals = _urdf_visuals(robot.urdf_path)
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

    def _draw_primitive(self, name: str, prim, rgb: tuple, opacity: float):
        s = self.server.scene
        if isinstance(prim, Box):   # no shadows: a big table shows shadow acne in software WebGL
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

    def set_q(self, q, kin=None) -> torch.Tensor:
        """Pose the arm at q (n,) (or at ``kin``, its FK, batch of one); returns the sphere centres (S,3)
        in the robot root frame."""
        if kin is None:
            kin = self.robot.kinematics(torch.as_tensor(np.asarray(q), dtype=torch.float64).reshape(1, -1))
        with self.server.atomic():
            for link, frame in self._link_frames.items():
                T = kin.transform(link)[0].numpy()
                frame.position, frame.wxyz = T[:3, 3], _wxyz(T[:3, :3])
            centers = kin.sphere_centers()[0] if self.robot.collision_spheres else torch.zeros(0, 3)
            for h, c in zip(self.spheres, centers.numpy()):
                h.position = c
        return centers

    def show_spheres(self, on: bool) -> None:
        for h in self.spheres:
            h.visible = on

    def show_pair(self, pair: dict | None) -> None:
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
                                                         _colormap(w, "YlOrRd", 0.25),
                                                         point_size=0.009, point_shape="circle")


def _rotation_to(z: np.ndarray) -> np.ndarray:
    """wxyz of a rotation taking +z onto the direction z."""
    z = z / np.linalg.norm(z)
    helper = np.array([1.0, 0, 0]) if abs(z[0]) < 0.9 else np.array([0, 1.0, 0])
    x = np.cross(helper, z)
    x /= np.linalg.norm(x)
    return _wxyz(np.stack([x, np.cross(z, x), z], axis=1))


def _short(level: str) -> str:
    """A level's name for the panel: its first task and how many more it stacks."""
    tasks = level.split("+")
    return tasks[0] if len(tasks) == 1 else f"{tasks[0]} (+{len(tasks) - 1} tasks)"


def _traces(ee: np.ndarray, returns: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Line segments (R*(T-1),2,3) of end-effector traces (R,T,3) and their colours by return."""
    seg = np.stack([ee[:, :-1], ee[:, 1:]], axis=2).reshape(-1, 2, 3)
    rgb = np.repeat(_colormap(returns), ee.shape[1] - 1, axis=0)
    return seg.astype(np.float32), np.repeat(rgb[:, None], 2, axis=1)


# ------------------------------------------------------------------------- a finished run

class RunView:
    """One trial of a run directory: traces, roll-out slider, play/pause, clearance pair and slacks.

    ``hierarchy_at(q) -> list[(level name, max |slack|)]`` recomputes the cascade at q
    (the run's hierarchy, see ``cli/view.py``); None shows no slacks. ``rollout`` and
    ``step`` (negative: from the end) are where the sliders start.
    """

    def __init__(self, server: viser.ViserServer, world: WorldView, data: dict, dt: float,
                 hierarchy_at: Callable[[np.ndarray], list[tuple[str, float]]] | None = None,
                 title: str = "", rollout: int = -1, step: int = 0):
        self.server, self.world, self.dt = server, world, float(dt)
        self.q, self.ee, self.R = data["q"], data["ee"], data["R"]
        self.hierarchy_at = hierarchy_at
        self._lock = threading.Lock()
        s, g = server.scene, server.gui
        if len(self.R):
            seg, rgb = _traces(self.ee, self.R)
            s.add_line_segments("/traces", seg, rgb, thickness=0.0015)
            self.current = s.add_spline_catmull_rom("/current", self.ee[0], thickness=0.007, color=(255, 120, 0))
        g.add_markdown(title)
        spheres = g.add_checkbox("collision spheres", initial_value=True)
        spheres.on_update(lambda _: world.show_spheres(spheres.value))
        n, T = len(self.R), self.q.shape[1] if len(self.R) else 1
        self.rollout = g.add_slider("roll-out", min=0, max=max(n - 1, 0), step=1,
                                    initial_value=range(max(n, 1))[rollout], disabled=n < 2)
        self.step = g.add_slider("step", min=0, max=T - 1, step=1, initial_value=range(T)[step])
        self.play = g.add_button("play / pause")
        self.info = g.add_markdown("")
        self.playing = False
        self.rollout.on_update(lambda _: self.show())
        self.step.on_update(lambda _: self.show())
        self.play.on_click(lambda _: self.toggle())
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._loop, daemon=True)
        self._thread.start()
        self.show()

    def toggle(self) -> None:
        self.playing = not self.playing

    def _loop(self) -> None:
        while not self._stop.wait(self.dt):
            if self.playing and len(self.R):
                self.step.value = (int(self.step.value) + 1) % self.q.shape[1]   # on_update calls show()

    def show(self) -> None:
        """Pose the arm at the current roll-out and step; update the pair and the slack panel."""
        if not len(self.R):
            self.info.content = "this trial logged no roll-out"
            return
        with self._lock:
            r, t = int(self.rollout.value), int(self.step.value)
            self.current.points = self.ee[r]
            centers = self.world.set_q(self.q[r, t])
            pair = binding_pair(self.world.robot, self.world.scene, centers)
            self.world.show_pair(pair)
            lines = [f"**roll-out {r}** return {self.R[r]:.3f}, step {t} (t = {t * self.dt:.2f} s)"]
            if pair is not None:
                lines.append(f"binding pair: sphere {pair['sphere']} ({pair['link']}) – {pair['obstacle']}, "
                             f"clearance {pair['clearance'] * 1e3:.1f} mm")
            if self.hierarchy_at is not None:
                lines.append("slack per level (max |w|):")
                lines += [f"- {_short(name)}: {value:.2e}" for name, value in self.hierarchy_at(self.q[r, t])]
            self.info.content = "\n\n".join(lines[:2]) + "\n\n" + "\n".join(lines[2:])

    def close(self) -> None:
        self._stop.set()


# ------------------------------------------------------------------------- live training

class LiveView:
    """A ``TrialRunner`` observer: the newest roll-out of each trial, streamed while the run trains.

    Called as ``view(runner, rows, results)`` at the end of every lockstep
    iteration (``TrialRunner.observers``). Draws each trial's newest learning
    roll-out as a trace coloured by return (over everything seen so far), poses
    the arm along the newest roll-out of the trial the slider picks, and shows
    its binding clearance pair and the largest safety slack the roll-out logged
    (the cascade is not re-solved here: the training thread owns the hierarchy).
    """

    def __init__(self, runner, host: str = "127.0.0.1", port: int = 8080):
        self.server = start_server(host, port)
        self.world = WorldView(self.server, runner.robot, runner.setup.scene)
        centers = getattr(runner.setup, "kernel_centers", None)
        self.kernel_xyz = kernel_points(runner.setup, centers) if centers is not None else None
        self.world.draw_kernels(self.kernel_xyz, None)
        self.dt = runner.dt
        g = self.server.gui
        g.add_markdown(f"**live: {runner.exp.name}** ({runner.robot.name}, {len(runner.trials)} trials)")
        spheres = g.add_checkbox("collision spheres", initial_value=True)
        spheres.on_update(lambda _: self.world.show_spheres(spheres.value))
        self.trial = g.add_slider("trial", min=0, max=max(len(runner.trials) - 1, 1), step=1, initial_value=0,
                                  disabled=len(runner.trials) < 2)
        self.info = g.add_markdown("waiting for the first roll-out")
        self.newest: dict[int, dict] = {}
        self._all_R: list[float] = []
        self._lock = threading.Lock()
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._loop, daemon=True)
        self._thread.start()
        print(f"viewer: http://{'localhost' if self.server.get_host() in ('127.0.0.1', '::1') else self.server.get_host()}"
              f":{self.server.get_port()}", flush=True)

    def __call__(self, runner, rows, results) -> None:
        for (t, kind, _), (batch, b, _d, _Q, R, _ok) in zip(rows, results):
            if kind != "learn":
                continue
            self.newest[t.index] = {"q": batch.q[b].float().numpy(), "ee": batch.ee[b].float().numpy(), "R": R,
                                    "slack": float(batch.safety_slack[b]), "n": t.learner.n_rollouts}
            self._all_R.append(R)
        lo, hi = min(self._all_R, default=0.0), max(self._all_R, default=1.0)
        for i, v in self.newest.items():
            rgb = _colormap(np.array([lo, v["R"], hi]))[1] if hi > lo else (120, 120, 120)
            self.server.scene.add_spline_catmull_rom(f"/traces/trial_{i}", v["ee"], thickness=0.003, color=rgb)
        if self.kernel_xyz is not None:
            trial = next((t for t in runner.trials if t.index == int(self.trial.value)), runner.trials[0])
            weights = getattr(trial.policy, "weights", None)
            if weights is not None:
                self.world.draw_kernels(self.kernel_xyz, weights.detach().numpy())

    def _loop(self) -> None:
        # ~25 frames/s, stepping through the roll-out at its own pace, and only while a browser watches: the
        # training thread shares the GIL with this one (per-step frames at load 6 cost it ~40% wall time).
        t, last = 0, time.perf_counter()
        while not self._stop.wait(max(self.dt, 0.04)):
            now = time.perf_counter()
            v = self.newest.get(int(self.trial.value))
            if v is None or not self.server.get_clients():
                last = now
                continue
            t = (t + max(1, round((now - last) / self.dt))) % len(v["q"])
            last = now
            centers = self.world.set_q(v["q"][t])
            pair = binding_pair(self.world.robot, self.world.scene, centers)
            self.world.show_pair(pair)
            text = f"trial {int(self.trial.value)}, roll-out {v['n']}: return {v['R']:.3f}, step {t}"
            if pair is not None:
                text += f"\n\nbinding pair: {pair['link']} – {pair['obstacle']}, {pair['clearance'] * 1e3:.1f} mm"
            self.info.content = text + f"\n\nlargest safety slack of the roll-out: {v['slack']:.2e}"

    def close(self) -> None:
        self._stop.set()
        self.server.stop()


# ------------------------------------------------------------------------- the demo hierarchy

class DemoLoop:
    """The demo hierarchy stepped in ``sim`` while a target and a box obstacle are moved under it.

    ``target`` (3,) and the box's centre are changed in place, so every task holding
    them sees the new values at the next step. The box follows its requested place at
    most ``obstacle_speed`` m/s: the avoidance level keeps the arm clear of an obstacle
    that moves no faster than the arm can give way (the task does not know it moves).
    """

    def __init__(self, robot: Robot, scene: Scene, hierarchy, target: torch.Tensor, obstacle: Box, sim,
                 q0: torch.Tensor | None = None, obstacle_speed: float = 0.1):
        self.robot, self.scene, self.hierarchy, self.sim = robot, scene, hierarchy, sim
        self.target, self.obstacle = target, obstacle
        self.obstacle_goal = obstacle.center.clone()
        self.obstacle_speed = float(obstacle_speed)
        self.q = sim.reset((robot.q_home if q0 is None else q0).unsqueeze(0))
        self.lowest = math.inf
        self.steps = 0
        self.lock = threading.Lock()

    def set_target(self, p) -> None:
        with self.lock:
            self.target.copy_(torch.as_tensor(np.asarray(p), dtype=torch.float64))

    def set_obstacle(self, p) -> None:
        with self.lock:
            self.obstacle_goal = torch.as_tensor(np.asarray(p), dtype=torch.float64).clone()

    def step(self) -> dict:
        """One control step; returns the binding pair and the distance to the target at the q it started from
        (``shown``; ``kin`` its FK), so that a view draws what was measured without another FK pass."""
        with self.lock:
            gap = self.obstacle_goal - self.obstacle.center
            reach = self.obstacle_speed * self.sim.dt
            if float(gap.norm()) > 0:
                self.obstacle.center.add_(gap * min(1.0, reach / float(gap.norm())))
            step = self.hierarchy.step(self.q)
            kin = step.kinematics   # the FK of the step's q: shown and measured, then the arm moves on
            pair = binding_pair(self.robot, self.scene, kin.sphere_centers()[0])
            dist = float((kin.ee_position()[0] - self.target).norm())
            self.shown, self.kin = self.q, kin
            self.q = self.sim.step(step.qdot)
            self.steps += 1
        if pair is not None:
            self.lowest = min(self.lowest, pair["clearance"])
        return {"pair": pair, "distance": dist}


def serve_demo(loop: DemoLoop, host: str = "127.0.0.1", port: int = 8080, seconds: float | None = None) -> float:
    """Serve ``loop`` in real time with draggable target and obstacle gizmos; returns the lowest clearance.

    Runs until Ctrl-C (or for ``seconds``).
    """
    server = start_server(host, port)
    world = WorldView(server, loop.robot, loop.scene)
    g = server.gui
    g.add_markdown("**demo hierarchy**: drag the red target and the plate; the cascade keeps the arm clear")
    info = g.add_markdown("")
    tc = server.scene.add_transform_controls("/gizmo_target", scale=0.12, disable_rotations=True,
                                             position=loop.target.numpy())
    oc = server.scene.add_transform_controls("/gizmo_obstacle", scale=0.15, disable_rotations=True,
                                             position=loop.obstacle.center.numpy())
    name = next(n for n, p in loop.scene.obstacles.items() if p is loop.obstacle)
    tc.on_update(lambda _: loop.set_target(tc.position))
    oc.on_update(lambda _: loop.set_obstacle(oc.position))
    print(f"viewer: http://{'localhost' if host in ('127.0.0.1', '::1') else host}:{server.get_port()}"
          "  (Ctrl-C to stop)", flush=True)
    start, dt = time.perf_counter(), loop.sim.dt
    try:
        while seconds is None or time.perf_counter() - start < seconds:
            out = loop.step()
            pair = out["pair"]
            with server.atomic():
                world.set_q(None, loop.kin)
                world.show_pair(pair)
                world.target.position = loop.target.numpy()
                world.obstacles[name].position = loop.obstacle.center.numpy()
            if pair is not None:
                info.content = (f"min clearance now {pair['clearance'] * 1e3:.1f} mm ({pair['link']}), "
                                f"lowest so far {loop.lowest * 1e3:.1f} mm\n\n"
                                f"distance to target {out['distance'] * 1e3:.0f} mm")
                if loop.steps % round(2.0 / dt) == 0:
                    pace = loop.steps * dt / (time.perf_counter() - start)   # < 1: the CPU cannot keep up
                    print(f"t = {loop.steps * dt:.0f} s: clearance {pair['clearance'] * 1e3:.1f} mm "
                          f"(lowest {loop.lowest * 1e3:.1f}), distance {out['distance'] * 1e3:.0f} mm, "
                          f"{pace:.2f}x real time", flush=True)
            time.sleep(max(0.0, start + loop.steps * dt - time.perf_counter()))   # real time
    except KeyboardInterrupt:
        pass
    finally:
        server.stop()
    return loop.lowest


def level_slacks(hierarchy, q) -> list[tuple[str, float]]:
    """(level name, max |slack|) of every level of ``hierarchy`` at q (n,)."""
    step = hierarchy.step(torch.as_tensor(np.asarray(q), dtype=torch.float64).reshape(1, -1))
    names = ["+".join(t.name for t in lvl) for lvl in hierarchy.levels]
    return [(n, float(w.abs().max()) if w.numel() else 0.0) for n, w in zip(names, step.solution.slacks)]


def wait_forever(stop: Sequence[Callable[[], None]] = ()) -> None:
    """Block until Ctrl-C, then run ``stop``."""
    try:
        while True:
            time.sleep(1.0)
    except KeyboardInterrupt:
        pass
    finally:
        for f in stop:
            f()
