"""The demo hierarchy with draggable target and obstacle: the arm follows through the cascade."""

from __future__ import annotations

import math
import threading
import time
from collections.abc import Callable, Sequence
from typing import TYPE_CHECKING, Any

import numpy as np
import numpy.typing as npt
import torch

from ..geometry import Box
from ..robot import Robot
from ..sim.scene import Scene
from .measures import binding_pair
from .world import WorldView, frame_camera, start_server

if TYPE_CHECKING:   # annotations only
    from ..hierarchy import TaskHierarchy
    from ..sim import Simulator


class DemoLoop:
    """The demo hierarchy stepped in ``sim`` while a target and a box obstacle are moved under it.

    ``target`` (3,) and the box's centre are changed in place, so every task holding
    them sees the new values at the next step. The box follows its requested place at
    most ``obstacle_speed`` m/s: the avoidance level keeps the arm clear of an obstacle
    that moves no faster than the arm can give way (the task does not know it moves).
    """

    def __init__(self, robot: Robot, scene: Scene, hierarchy: TaskHierarchy, target: torch.Tensor, obstacle: Box,
                 sim: Simulator, q0: torch.Tensor | None = None, obstacle_speed: float = 0.1) -> None:
        self.robot, self.scene, self.hierarchy, self.sim = robot, scene, hierarchy, sim
        self.target, self.obstacle = target, obstacle
        self.obstacle_goal = obstacle.center.clone()
        self.obstacle_speed = float(obstacle_speed)
        self.q = sim.reset((robot.q_home if q0 is None else q0).unsqueeze(0))
        self.lowest = math.inf
        self.steps = 0
        self.lock = threading.Lock()

    def set_target(self, p: npt.ArrayLike) -> None:
        with self.lock:
            self.target.copy_(torch.as_tensor(np.asarray(p), dtype=torch.float64))

    def set_obstacle(self, p: npt.ArrayLike) -> None:
        with self.lock:
            self.obstacle_goal = torch.as_tensor(np.asarray(p), dtype=torch.float64).clone()

    def step(self) -> dict[str, Any]:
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
    frame_camera(server, loop.robot, loop.scene)
    g = server.gui
    g.add_markdown("**demo hierarchy**: drag the red target and the plate; the cascade keeps the arm clear")
    info = g.add_markdown("")
    tc = server.scene.add_transform_controls("/gizmo_target", scale=0.12, disable_rotations=True,
                                             position=loop.target.numpy())
    oc = server.scene.add_transform_controls("/gizmo_obstacle", scale=0.15, disable_rotations=True,
                                             position=loop.obstacle.center.numpy())
    name = next(n for n, p in loop.scene.obstacles.items() if p is loop.obstacle)
    obstacle_handle = world.obstacles[name]
    assert obstacle_handle is not None   # the obstacle is a Box: always drawn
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
                assert world.target is not None   # the demo scene has its target
                world.target.position = loop.target.numpy()
                obstacle_handle.position = loop.obstacle.center.numpy()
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
