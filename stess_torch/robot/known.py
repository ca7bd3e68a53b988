"""The robots ``Robot.load`` knows by name: their URDFs, end effectors, home poses and collision spheres."""

from __future__ import annotations

import math
from pathlib import Path

__all__ = ["KNOWN_ROBOTS", "HAND_SPHERES"]

_ASSETS = Path(__file__).resolve().parents[1] / "assets"


# --------------------------------------------------------------------------------------------
# The hand-typed spheres the pybullet_data arms used before spheres were fitted to their meshes
# (stess_torch/robot/spheres/). Kept only as the comparison in docs/results/spheres.md and
# tests/test_spheres.py: they enclose every mesh *vertex* but not the surface (panda_link5's
# long faces pass up to 76 mm outside them). Robot.load uses the fitted spheres. Centres (m)
# in each link's frame; the panda finger spheres sit on the finger links.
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
    "lbr_iiwa_link_1": [((0.000, 0.000, 0.022), 0.095),
                        ((0.000, -0.035, 0.119), 0.094), ((0.000, -0.035, 0.203), 0.094)],
    "lbr_iiwa_link_2": [((0.000, -0.001, 0.042), 0.097),
                        ((0.007, 0.064, 0.030), 0.096), ((-0.001, 0.172, 0.003), 0.091)],
    "lbr_iiwa_link_3": [((0.000, 0.046, 0.216), 0.084),
                        ((-0.001, 0.026, 0.148), 0.086), ((0.000, 0.000, 0.041), 0.086)],
    "lbr_iiwa_link_4": [((0.000, 0.160, 0.001), 0.081),
                        ((0.002, 0.071, 0.030), 0.084), ((0.000, -0.001, 0.042), 0.082)],
    "lbr_iiwa_link_5": [((0.000, 0.068, 0.194), 0.084),
                        ((-0.008, 0.047, 0.059), 0.078), ((0.000, 0.000, 0.030), 0.078)],
    "lbr_iiwa_link_6": [((-0.001, -0.023, 0.000), 0.080), ((0.002, 0.028, -0.011), 0.084)],
    "lbr_iiwa_link_7": [((0.000, 0.000, 0.006), 0.054)],
}


def _pybullet_urdf(relative: str) -> Path:
    import pybullet_data  # imported lazily: only the pybullet_data robots need it

    return Path(pybullet_data.getDataPath()) / relative


HAND_SPHERES: dict[str, _Spheres] = {"panda": _PANDA_SPHERES, "iiwa": _IIWA_SPHERES}

_DEG = math.pi / 180

# name -> how to build it. q_home values are in q (kinematic-chain) order. No "collision_spheres":
# YuMi's are its URDF's own spheres, panda's and iiwa's are fitted to their collision meshes.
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
        off_chain_joint_positions={"panda_finger_joint1": 0.04, "panda_finger_joint2": 0.04},
    ),
    "iiwa": dict(
        urdf=lambda: _pybullet_urdf("kuka_iiwa/model.urdf"),
        end_link="lbr_iiwa_link_7",
        q_home=[0.0, 30 * _DEG, 0.0, -90 * _DEG, 0.0, 60 * _DEG, 0.0],
    ),
}
