"""Robot and Kinematics against PyBullet, finite differences, the YuMi fact sheet (docs/protocol.md) and the
collision meshes."""

import math
import struct
import xml.etree.ElementTree as ET
from pathlib import Path

import numpy as np
import pybullet as p
import pytest
import torch

from stess_torch.robot import KNOWN_ROBOTS, CollisionSphere, Robot
from stess_torch.robot.known import HAND_SPHERES

YUMI_URDF = Path(__file__).resolve().parents[1] / "stess_torch" / "assets" / "yumi" / "yumi_right.urdf"


def load(name):
    # "yumi_finger": the YuMi chain down to one finger, the one chain here with a prismatic joint
    if name == "yumi_finger":
        return Robot.from_urdf(YUMI_URDF, end_link="gripper_r_finger_r")
    return Robot.load(name)


ROBOTS = ["yumi_right", "panda", "iiwa", "yumi_finger"]


@pytest.fixture(scope="module")
def robots():
    return {name: load(name) for name in ROBOTS}


@pytest.fixture(scope="module")
def bullet():
    cid = p.connect(p.DIRECT)
    yield cid
    p.disconnect(cid)


def random_q(robot, B, seed):
    u = torch.rand(B, robot.n_dof, generator=torch.Generator().manual_seed(seed), dtype=torch.float64)
    lo, hi = robot.q_lower.clamp(min=-math.pi), robot.q_upper.clamp(max=math.pi)
    return lo + (0.05 + 0.9 * u) * (hi - lo)   # inside the limits, so central differences stay legal


class BulletArm:
    """One robot's URDF in PyBullet, posed by joint name, links found by URDF link name."""

    def __init__(self, robot, cid):
        self.cid = cid
        self.body = p.loadURDF(str(robot.urdf_path), useFixedBase=True, physicsClientId=cid)
        self.link = {p.getBodyInfo(self.body, physicsClientId=cid)[0].decode(): -1}
        self.joint, self.movable = {}, []
        for i in range(p.getNumJoints(self.body, physicsClientId=cid)):
            info = p.getJointInfo(self.body, i, physicsClientId=cid)
            self.link[info[12].decode()] = i
            self.joint[info[1].decode()] = i
            if info[2] != p.JOINT_FIXED:
                self.movable.append(info[1].decode())
        self.robot = robot

    def set(self, q, extra=None):
        values = dict(zip(self.robot.joint_names, q.tolist(), strict=True), **(extra or {}))
        for name, v in values.items():
            p.resetJointState(self.body, self.joint[name], v, physicsClientId=self.cid)
        return [values.get(n, 0.0) for n in self.movable]

    def frame(self, link):
        """URDF link frame (4,4) in the world; the fixed base sits at the origin."""
        if self.link[link] == -1:
            return np.eye(4)
        s = p.getLinkState(self.body, self.link[link], computeForwardKinematics=True, physicsClientId=self.cid)
        T = np.eye(4)
        T[:3, :3] = np.array(p.getMatrixFromQuaternion(s[5])).reshape(3, 3)
        T[:3, 3] = s[4]
        return T

    def inertial(self, link):
        """Pose (R, t) of the link's centre-of-mass frame in its URDF link frame."""
        s = p.getLinkState(self.body, self.link[link], physicsClientId=self.cid)
        return np.array(p.getMatrixFromQuaternion(s[3])).reshape(3, 3), np.array(s[2])


# --- YuMi facts (docs/protocol.md, "The YuMi arm") ------------------------------------------------

def test_yumi_check_value_gripper_base_at_zero(robots):
    kin = robots["yumi_right"].kinematics(torch.zeros(7, dtype=torch.float64))
    T_body_gripper = torch.linalg.inv(kin.transform("yumi_body")) @ kin.transform("gripper_r_base")
    assert T_body_gripper[:3, 3].tolist() == pytest.approx([0.5685, 0.0059, 0.4146], abs=1e-3)
    assert kin.position("yumi_body").tolist() == pytest.approx([0.0, 0.0, 0.1], abs=1e-12)
    # the TCP is 114.2 mm out along the flange's z axis
    flange_z = kin.axis("yumi_link_7_r", [0, 0, 1])
    tcp = kin.position("yumi_link_7_r") + 0.1142 * flange_z
    assert kin.ee_position().tolist() == pytest.approx(tcp.tolist(), abs=1e-7)


def test_yumi_urdf_limits_follow_yumi_md(robots):
    r = robots["yumi_right"]
    deg = torch.tensor([[-168.5, 168.5], [-143.5, 43.5], [-168.5, 168.5], [-123.5, 80],
                        [-290, 290], [-88, 138], [-229, 229]], dtype=torch.float64) * math.pi / 180
    assert r.joint_names == [f"yumi_joint_{i}_r" for i in (1, 2, 7, 3, 4, 5, 6)]
    assert torch.allclose(r.q_lower, deg[:, 0], atol=1e-8) and torch.allclose(r.q_upper, deg[:, 1], atol=1e-8)
    speed = torch.tensor([180, 180, 180, 180, 400, 400, 400], dtype=torch.float64) * math.pi / 180
    assert torch.allclose(r.qd_max, speed, atol=1e-8)


def test_home_poses_inside_limits_and_yumi_home_in_front(robots):
    for name in ("yumi_right", "panda", "iiwa"):
        r = robots[name]
        assert bool(((r.q_home > r.q_lower) & (r.q_home < r.q_upper)).all()), name
    r = robots["yumi_right"]
    kin = r.kinematics(r.q_home)
    x, y, z = kin.ee_position().tolist()
    assert 0.25 < x < 0.5 and -0.4 < y < -0.1 and 0.2 < z < 0.4
    assert float(kin.axis(r.ee_link, [0, 0, 1])[2]) < -0.8     # gripper points down
    assert float((kin.sphere_centers()[:, 2] - r.sphere_radii).min()) > 0.05   # above the table


# --- forward kinematics -----------------------------------------------------------------------

@pytest.mark.parametrize("name", ROBOTS)
def test_fk_matches_pybullet(robots, bullet, name):
    robot = robots[name]
    arm = BulletArm(robot, bullet)
    q = random_q(robot, 20, seed=1)
    kin = robot.kinematics(q)
    for b in range(len(q)):
        arm.set(q[b])
        for link in robot.link_names:
            T = kin.transform(link)[b].numpy()
            T_ref = arm.frame(link)
            assert np.abs(T[:3, 3] - T_ref[:3, 3]).max() < 1e-6, (name, link)
            assert np.abs(T[:3, :3] - T_ref[:3, :3]).max() < 1e-6, (name, link)


def test_yumi_spheres_match_pybullet_collision_shapes(robots, bullet):
    """The controller's spheres are the URDF's: same count, radii and world centres (fingers open)."""
    robot = robots["yumi_right"]
    arm = BulletArm(robot, bullet)
    fingers = {"gripper_r_joint": 0.025, "gripper_r_joint_m": 0.025}
    q = random_q(robot, 3, seed=2)
    ours = robot.kinematics(q).sphere_centers()
    for b in range(len(q)):
        arm.set(q[b], fingers)
        ref = []
        for link, idx in arm.link.items():
            for shape in p.getCollisionShapeData(arm.body, idx, physicsClientId=bullet):
                assert shape[2] == p.GEOM_SPHERE
                T = arm.frame(link)
                # PyBullet gives a link's collision frames relative to its centre-of-mass frame
                R_c, t_c = arm.inertial(link) if idx >= 0 else (np.eye(3), np.zeros(3))
                ref.append((T[:3, :3] @ (R_c @ np.array(shape[5]) + t_c) + T[:3, 3], shape[3][0]))
        assert len(ref) == len(robot.collision_spheres) == 21
        matched = set()
        for c, r in ref:
            d = np.linalg.norm(ours[b].numpy() - c, axis=1) + 10 * np.abs(robot.sphere_radii.numpy() - r)
            i = int(np.argmin(d))
            assert d[i] < 1e-6 and i not in matched
            matched.add(i)
    finger_spheres = [s for s in robot.collision_spheres
                      if s.link == "gripper_r_base" and abs(float(s.center[0])) > 0.02]
    assert len(finger_spheres) == 4      # finger spheres carried onto gripper_r_base, 25 mm out


# --- Jacobians --------------------------------------------------------------------------------

def fd_jacobian(fn, q, eps=1e-6):
    cols = []
    for j in range(q.shape[-1]):
        dq = torch.zeros_like(q)
        dq[..., j] = eps
        cols.append((fn(q + dq) - fn(q - dq)) / (2 * eps))
    return torch.stack(cols, dim=-1)


@pytest.mark.parametrize("name", ROBOTS)
def test_point_and_axis_jacobians_match_finite_differences(robots, name):
    robot = robots[name]
    gen = torch.Generator().manual_seed(3)
    q = random_q(robot, 4, seed=4)
    kin = robot.kinematics(q)
    for _ in range(6):
        link = robot.link_names[int(torch.randint(len(robot.link_names), (1,), generator=gen))]
        point = (torch.rand(3, generator=gen, dtype=torch.float64) - 0.5) * 0.2
        axis = torch.nn.functional.normalize(torch.randn(3, generator=gen, dtype=torch.float64), dim=0)
        Jp = fd_jacobian(lambda x, link=link, point=point: robot.kinematics(x).position(link, point), q)
        Ja = fd_jacobian(lambda x, link=link, axis=axis: robot.kinematics(x).axis(link, axis), q)
        assert torch.allclose(kin.point_jacobian(link, point), Jp, atol=1e-7), link
        assert torch.allclose(kin.axis_jacobian(link, axis), Ja, atol=1e-7), link
    if robot.collision_spheres:
        Js = fd_jacobian(lambda x: robot.kinematics(x).sphere_centers(), q)
        assert torch.allclose(kin.sphere_jacobians(), Js, atol=1e-7)
    Je = fd_jacobian(lambda x: robot.kinematics(x).ee_position(), q)
    assert torch.allclose(kin.ee_jacobian(), Je, atol=1e-7)


@pytest.mark.parametrize("name", ROBOTS)
def test_point_jacobian_matches_pybullet(robots, bullet, name):
    robot = robots[name]
    arm = BulletArm(robot, bullet)
    gen = torch.Generator().manual_seed(5)
    q = random_q(robot, 4, seed=6)
    kin = robot.kinematics(q)
    cols = [arm.movable.index(j) for j in robot.joint_names]
    for b in range(len(q)):
        full = arm.set(q[b])                  # every movable joint, fingers included
        zeros = [0.0] * len(full)
        for link in robot.link_names[1:]:     # PyBullet has no Jacobian for the fixed base
            point = ((torch.rand(3, generator=gen, dtype=torch.float64) - 0.5) * 0.2).numpy()
            # PyBullet 3.2.7 reads localPosition in the URDF link frame (its own jacobian example
            # passes localInertialFramePosition to get the centre-of-mass Jacobian); our YuMi, Panda
            # and iiwa links all have offset inertial frames, so a COM-frame reading would fail here
            lin, _ = p.calculateJacobian(arm.body, arm.link[link], point.tolist(), full, zeros, zeros,
                                         physicsClientId=bullet)
            J_ref = np.array(lin)[:, cols]
            J = kin.point_jacobian(link, torch.from_numpy(point))[b].numpy()
            assert np.abs(J - J_ref).max() < 1e-6, (name, link)


def test_jacobians_are_zero_for_joints_that_do_not_move_the_link(robots):
    robot = robots["yumi_right"]
    kin = robot.kinematics(robot.q_home)
    assert kin.point_jacobian("yumi_link_3_r", [0.1, 0.0, 0.0])[:, 3:].abs().max() == 0
    assert kin.point_jacobian("yumi_body").abs().max() == 0
    assert kin.axis_jacobian("yumi_link_2_r", [1.0, 0, 0])[:, 2:].abs().max() == 0


# --- batching, dtype, errors ------------------------------------------------------------------

def test_batched_and_unbatched_agree(robots):
    robot = robots["yumi_right"]
    q = random_q(robot, 5, seed=7)
    kin = robot.kinematics(q)
    for b in (0, 3):
        one = robot.kinematics(q[b])
        assert one.transform("yumi_link_5_r").shape == (4, 4)
        assert one.ee_jacobian().shape == (3, 7) and one.sphere_jacobians().shape == (21, 3, 7)
        assert torch.allclose(one.sphere_centers(), kin.sphere_centers()[b], atol=1e-14)
        assert torch.allclose(one.sphere_jacobians(), kin.sphere_jacobians()[b], atol=1e-14)
        assert torch.allclose(one.ee_jacobian(), kin.ee_jacobian()[b], atol=1e-14)
        assert torch.allclose(one.axis_jacobian("gripper_r_tcp", [0, 0, 1]),
                              kin.axis_jacobian("gripper_r_tcp", [0, 0, 1])[b], atol=1e-14)
    # per-sample points (B,3) equal one point at a time
    pts = torch.rand(5, 3, dtype=torch.float64)
    Jb = kin.point_jacobian("yumi_link_6_r", pts)
    assert torch.allclose(Jb[2], kin.point_jacobian("yumi_link_6_r", pts[2])[2], atol=1e-14)
    assert kin.q.shape == (5, 7) and robot.kinematics(q[0]).q.shape == (7,)


@pytest.mark.parametrize("name", ROBOTS)
def test_sphere_jacobians_of_chosen_spheres_equal_those_of_all(robots, name):
    # The clearance task asks for its kept spheres only: the same numbers. Selecting before or after the
    # products is a different order of operations, so on another SIMD width the last bit can differ
    # (5.6e-17 seen on an AVX2 CPU): compared to 1e-14, not bit for bit.
    from stess_torch.errors import InputError
    robot = robots[name]
    S = len(robot.collision_spheres)
    q = random_q(robot, 4, seed=11)
    kin = robot.kinematics(q)
    idx = torch.randint(0, S, (4, 5), generator=torch.Generator().manual_seed(3))
    every = kin.sphere_jacobians()
    chosen = every.gather(1, idx[..., None, None].expand(-1, -1, 3, robot.n_dof))
    torch.testing.assert_close(kin.sphere_jacobians(idx), chosen, rtol=0.0, atol=1e-14)
    torch.testing.assert_close(robot.kinematics(q[1]).sphere_jacobians(idx[1]), every[1, idx[1]], rtol=0.0, atol=1e-14)
    with pytest.raises(InputError, match="out of range"):
        kin.sphere_jacobians(torch.full((4, 2), S))
    with pytest.raises(InputError, match="integer"):
        kin.sphere_jacobians(torch.zeros(4, 2))
    with pytest.raises(InputError, match="rows"):
        kin.sphere_jacobians(idx[:2])


def test_to_float32_gives_float32_and_same_numbers(robots):
    robot = robots["yumi_right"]
    r32 = robot.to(dtype=torch.float32)
    assert robot.dtype == torch.float64      # a copy: the original is untouched
    q = random_q(robot, 3, seed=8)
    k64, k32 = robot.kinematics(q), r32.kinematics(q.float())
    for t in (k32.transform("gripper_r_base"), k32.sphere_jacobians(), k32.ee_jacobian(), r32.q_home, r32.qd_max):
        assert t.dtype == torch.float32
    assert torch.allclose(k32.ee_position().double(), k64.ee_position(), atol=1e-5)
    assert torch.allclose(k32.sphere_jacobians().double(), k64.sphere_jacobians(), atol=1e-5)


def test_gradients_flow_through_fk(robots):
    robot = robots["yumi_right"]
    q = robot.q_home.clone().requires_grad_(True)
    robot.kinematics(q).ee_position().sum().backward()
    J = robot.kinematics(robot.q_home).ee_jacobian()
    assert torch.allclose(q.grad, J.sum(0), atol=1e-10)


def test_clear_errors(robots):
    robot = robots["yumi_right"]
    with pytest.raises(ValueError, match="known robots.*iiwa.*panda.*yumi_right"):
        Robot.load("yumi_left")
    with pytest.raises(ValueError, match=r"expected shape \(7,\) or \(B, 7\).*got shape \(2, 6\)"):
        robot.kinematics(torch.zeros(2, 6))
    with pytest.raises(ValueError, match=r"got shape \(2, 3, 7\)"):
        robot.kinematics(torch.zeros(2, 3, 7))
    kin = robot.kinematics(robot.q_home)
    for call in (lambda: kin.transform("gripper_r_finger_r"), lambda: kin.point_jacobian("nope"),
                 lambda: kin.axis("yumi_link_8_r", [0, 0, 1])):
        with pytest.raises(KeyError, match="valid links.*yumi_link_1_r"):
            call()
        with pytest.raises(ValueError):
            call()
    with pytest.raises(ValueError, match="point: expected shape"):
        kin.position("yumi_link_2_r", [1.0, 2.0])
    with pytest.raises(ValueError, match="end_link: unknown link 'hand'"):
        Robot.from_urdf(YUMI_URDF, end_link="hand")
    with pytest.raises(ValueError, match="q_home is outside the joint limits"):
        Robot.from_urdf(YUMI_URDF, end_link="gripper_r_tcp", q_home=[0, 1.0, 0, 0, 0, 0, 0])
    bare = Robot.from_urdf(YUMI_URDF, end_link="gripper_r_tcp", collision_spheres=[])
    with pytest.raises(ValueError, match="no collision spheres"):
        bare.kinematics(bare.q_home).sphere_centers()


def test_custom_spheres_and_off_chain_mapping():
    spheres = [CollisionSphere("gripper_r_finger_l", torch.tensor([0.0, 0.0, 0.01], dtype=torch.float64), 0.01)]
    r = Robot.from_urdf(YUMI_URDF, "gripper_r_tcp", collision_spheres=spheres,
                        off_chain_joint_positions={"gripper_r_joint_m": 0.02})
    (s,) = r.collision_spheres
    # finger_l frame: (0, 0.0065, 0.0837) yawed by pi; opening moves it along -x of its frame = +x here
    assert s.link == "gripper_r_base"
    assert s.center.tolist() == pytest.approx([0.02, 0.0065, 0.0937], abs=1e-12)


# --- the old hand-typed sphere tables: every vertex inside (the surface is not: tests/test_spheres.py) ---

def mesh_vertices(path):
    path = Path(path)
    if path.suffix == ".obj":
        return np.array([[float(v) for v in line.split()[1:4]] for line in path.read_text().splitlines()
                         if line.startswith("v ")])
    data = path.read_bytes()    # binary STL: 80-byte header, count, 50 bytes per triangle
    n = struct.unpack("<I", data[80:84])[0]
    tri = np.frombuffer(data[84:84 + 50 * n], dtype=np.dtype([("n", "<3f4"), ("v", "<9f4"), ("a", "<u2")]))
    return tri["v"].reshape(-1, 3).astype(np.float64)


@pytest.mark.parametrize("name", ["panda", "iiwa"])
def test_hand_written_spheres_enclose_the_mesh_vertices(name):
    spec = dict(KNOWN_ROBOTS[name], collision_spheres=HAND_SPHERES[name])
    urdf = Path(spec["urdf"]())
    root = ET.parse(urdf).getroot()
    for link in root.findall("link"):
        spheres = spec["collision_spheres"].get(link.get("name"))
        if not spheres:
            continue
        C = np.array([c for c, _ in spheres])
        R = np.array([r for _, r in spheres])
        for col in link.findall("collision"):
            mesh, origin = col.find("geometry/mesh"), col.find("origin")
            V = mesh_vertices(urdf.parent / mesh.get("filename").replace("package://", ""))
            rpy = [float(v) for v in origin.get("rpy", "0 0 0").split()] if origin is not None else [0, 0, 0]
            xyz = [float(v) for v in origin.get("xyz", "0 0 0").split()] if origin is not None else [0, 0, 0]
            assert rpy[0] == rpy[1] == 0          # only yaw flips occur in these URDFs
            c, s = math.cos(rpy[2]), math.sin(rpy[2])
            V = V @ np.array([[c, -s, 0], [s, c, 0], [0, 0, 1]]).T + np.array(xyz)
            inside = (np.linalg.norm(V[:, None] - C[None], axis=-1) <= R + 1e-9).any(axis=1)
            assert inside.all(), (name, link.get("name"), int((~inside).sum()))


def test_negative_axes_and_continuous_joint(tmp_path, bullet):
    """A URDF with -z axes, a continuous joint and offset inertials: FK vs PyBullet, Jacobians vs FD."""
    def link(name):
        return (f'<link name="{name}"><inertial><origin xyz="0.01 0.02 0.03"/><mass value="1"/>'
                f'<inertia ixx="0.01" iyy="0.01" izz="0.01" ixy="0" ixz="0" iyz="0"/></inertial></link>')

    def joint(name, kind, parent, child, xyz, rpy, axis, limit=True):
        lim = '<limit lower="-2" upper="2" effort="1" velocity="3"/>' if limit else ""
        return (f'<joint name="{name}" type="{kind}"><parent link="{parent}"/><child link="{child}"/>'
                f'<origin xyz="{xyz}" rpy="{rpy}"/><axis xyz="{axis}"/>{lim}</joint>')

    urdf = tmp_path / "toy.urdf"
    urdf.write_text('<robot name="toy">' + "".join(link(n) for n in "abcd")
                    + joint("j1", "revolute", "a", "b", "0 0 0.2", "0 0 0", "0 0 -1")
                    + joint("j2", "continuous", "b", "c", "0.1 0 0.3", "0.3 -0.2 0.1", "0 0 1", limit=False)
                    + joint("j3", "revolute", "c", "d", "0 0.25 0", "1.5707963267948966 0 0", "0 0 -1")
                    + "</robot>")
    robot = Robot.from_urdf(urdf, end_link="d", tcp_offset=(0.05, 0.0, 0.1))
    assert robot.q_upper[1] == math.inf and robot.q_home.tolist() == [0.0, 0.0, 0.0]
    assert robot.tables.axis_sign is not None   # the sign branch of the Jacobian basis is the one under test
    q = random_q(robot, 5, seed=9)
    kin = robot.kinematics(q)
    arm = BulletArm(robot, bullet)
    for b in range(len(q)):
        arm.set(q[b])
        for name in "bcd":
            assert np.abs(kin.transform(name)[b].numpy() - arm.frame(name)).max() < 1e-6   # PyBullet: ~float32
    Je = fd_jacobian(lambda x: robot.kinematics(x).ee_position(), q)
    Ja = fd_jacobian(lambda x: robot.kinematics(x).axis("c", [0.6, 0.0, 0.8]), q)
    assert torch.allclose(kin.ee_jacobian(), Je, atol=1e-8)
    assert torch.allclose(kin.axis_jacobian("c", [0.6, 0.0, 0.8]), Ja, atol=1e-8)
