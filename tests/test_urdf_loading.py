"""Arms by URDF path only, as people have their files: declarations, package:// meshes, an automatic start,
and runs of them that replay."""

import shutil
from pathlib import Path

import pybullet_data
import pytest
import torch
from hydra import compose, initialize_config_module

from stess_torch.errors import InputError, StessError
from stess_torch.robot import Robot

DATA = Path(pybullet_data.getDataPath())
KUKA = (DATA / "kuka_iiwa" / "model.urdf", "lbr_iiwa_link_7")

# A unit cube of 0.1 m as OBJ text: the mesh every small URDF below points at.
CUBE_OBJ = "\n".join(
    [f"v {x} {y} {z}" for x in (-0.05, 0.05) for y in (-0.05, 0.05) for z in (-0.05, 0.05)]
    + ["f 1 3 4 2", "f 5 6 8 7", "f 1 2 6 5", "f 3 7 8 4", "f 1 5 7 3", "f 2 4 8 6"]) + "\n"


def arm_urdf(mesh_uri: str, *, declaration: bool = True, lower: float = -1.0, upper: float = 1.0) -> str:
    """Two links and a revolute joint; the moving link collides a mesh at ``mesh_uri``."""
    head = '<?xml version="1.0" encoding="utf-8"?>\n' if declaration else ""
    return head + f"""<robot name="tiny">
  <link name="base"><collision><geometry><box size="0.1 0.1 0.1"/></geometry></collision></link>
  <link name="arm"><collision><origin xyz="0 0 0.2"/><geometry><mesh filename="{mesh_uri}"/></geometry>
    </collision></link>
  <joint name="j1" type="revolute"><parent link="base"/><child link="arm"/><axis xyz="0 0 1"/>
    <limit lower="{lower}" upper="{upper}" effort="1" velocity="1"/></joint>
  <transmission name="t1"><mechanicalReduction>reduction</mechanicalReduction></transmission>
</robot>
"""


def write_package(root: Path, mesh: str = "cube.obj") -> Path:
    """root/my_arm_description/meshes/<mesh>: a ROS-style package folder holding the cube."""
    meshes = root / "my_arm_description" / "meshes"
    meshes.mkdir(parents=True)
    if mesh.endswith(".obj"):
        (meshes / mesh).write_text(CUBE_OBJ)
    else:   # the same cube through trimesh's writer (STL)
        import trimesh

        trimesh.load(file_obj=__import__("io").StringIO(CUBE_OBJ), file_type="obj").export(meshes / mesh)
    return root


# ---- item 1: URDF loading ------------------------------------------------------------------------

def test_a_xacro_urdf_with_an_encoding_declaration_loads():
    """pybullet_data's xArm6: an XML declaration, <transmission> with a word where a number belongs."""
    urdf = DATA / "xarm" / "xarm6_robot.urdf"
    assert urdf.read_bytes().startswith(b'<?xml version="1.0" encoding="utf-8"?>')
    robot = Robot.from_urdf(urdf, "link6")
    assert robot.n_dof == 6 and len(robot.collision_spheres) > 0
    assert {s.link for s in robot.collision_spheres} >= {"link2", "link6"}


@pytest.mark.parametrize("mesh", ["cube.obj", "cube.stl"])
def test_package_uris_resolve_in_ancestors_package_dirs_and_ros_package_path(tmp_path, monkeypatch, mesh):
    uri = f"package://my_arm_description/meshes/{mesh}"
    monkeypatch.delenv("ROS_PACKAGE_PATH", raising=False)
    # inside the package's own tree: found among the URDF's ancestors
    pkgs = write_package(tmp_path / "ws" / "src", mesh)
    inside = pkgs / "my_arm_description" / "urdf" / "arm.urdf"
    inside.parent.mkdir()
    inside.write_text(arm_urdf(uri))
    spheres = Robot.from_urdf(inside, "arm").collision_spheres
    assert spheres and all(float(torch.as_tensor(s.center).norm()) < 0.3 for s in spheres)
    # elsewhere: not found, and the error says where it looked and which file asked
    elsewhere = tmp_path / "elsewhere" / "arm.urdf"
    elsewhere.parent.mkdir()
    elsewhere.write_text(arm_urdf(uri))
    with pytest.raises(StessError, match="ROS_PACKAGE_PATH") as e:
        Robot.from_urdf(elsewhere, "arm")
    assert "arm.urdf" in str(e.value) and mesh in str(e.value)
    # found through package_dirs (the folder holding the package, or the package folder itself) ...
    for folder in (pkgs, pkgs / "my_arm_description"):
        assert len(Robot.from_urdf(elsewhere, "arm", package_dirs=[folder]).collision_spheres) == len(spheres)
    # ... and through ROS_PACKAGE_PATH
    monkeypatch.setenv("ROS_PACKAGE_PATH", f"{tmp_path / 'nowhere'}:{pkgs}")
    assert len(Robot.from_urdf(elsewhere, "arm").collision_spheres) == len(spheres)


def test_robot_package_dirs_reaches_the_robot(tmp_path, monkeypatch):
    from stess_torch.runs.factories import make_robot

    monkeypatch.delenv("ROS_PACKAGE_PATH", raising=False)
    pkgs = write_package(tmp_path / "pkgs")
    urdf = tmp_path / "arm.urdf"
    urdf.write_text(arm_urdf("package://my_arm_description/meshes/cube.obj"))
    with initialize_config_module("stess_torch.conf", version_base="1.3"):
        cfg = compose("config", overrides=["robot=urdf", f"robot.urdf={urdf}", "robot.end_link=arm",
                                           f"robot.package_dirs=[{pkgs}]"])
    assert make_robot(cfg.robot).collision_spheres


@pytest.mark.parametrize("text, says", [
    ("<robot name='x'><link name='a'></robot>", "not well-formed"),
    ("<sdf version='1.6'/>", "<sdf>"),
    (arm_urdf("cube.obj", lower=1.0, upper=-1.0), "lower limit 1.0 > upper limit -1.0"),
    (arm_urdf("cube.obj").replace('xyz="0 0 1"', 'xyz="0 0"'), "malformed <joint name='j1'>"),
])
def test_every_parse_failure_is_a_stess_error_naming_the_file(tmp_path, text, says):
    (tmp_path / "cube.obj").write_text(CUBE_OBJ)
    urdf = tmp_path / "broken_arm.urdf"
    urdf.write_text(text)
    with pytest.raises(StessError) as e:
        Robot.from_urdf(urdf, "arm")
    assert "broken_arm.urdf" in str(e.value) and says in str(e.value), str(e.value)
    assert "q_home" not in str(e.value)


def test_read_urdf_drops_transmissions_and_keeps_the_chain(tmp_path):
    from stess_torch.robot.urdf import read_urdf

    (tmp_path / "cube.obj").write_text(CUBE_OBJ)
    urdf = tmp_path / "arm.urdf"
    urdf.write_text(arm_urdf("cube.obj"))
    parsed = read_urdf(urdf)
    assert parsed.root.find("transmission") is None and parsed.name == "tiny"
    assert Robot.from_urdf(urdf, "arm").joint_names == ["j1"]


# ---- item 2: robot=urdf robot.urdf=PATH robot.end_link=LINK alone ---------------------------------

def urdf_config(urdf: Path, end_link: str, exp: str, *extra: str):
    with initialize_config_module("stess_torch.conf", version_base="1.3"):
        return compose("config", overrides=["robot=urdf", f"robot.urdf={urdf}", f"robot.end_link={end_link}",
                                            f"exp={exp}", "sim=bullet", *extra])


@pytest.fixture(scope="module")
def kuka_plane():
    """The iiwa by its URDF only, in Exp 3: robot, config and setup."""
    from stess_torch.experiments.reach import build_reach
    from stess_torch.runs.factories import make_robot

    cfg = urdf_config(*KUKA, "reach2d_plane")
    robot = make_robot(cfg.robot)
    return robot, cfg, build_reach(cfg.exp, robot)


def test_an_arm_by_urdf_alone_starts_clear_of_the_plate_itself_and_its_limits(kuka_plane):
    from stess_torch.runs.checks import check_start
    from stess_torch.sim import BulletSim

    robot, cfg, setup = kuka_plane
    sim = BulletSim(robot, setup.scene, dt=float(cfg.sim.dt))
    try:
        check_start(setup, sim, robot)              # PyBullet's meshes clear of the plate: no ConfigError
        sim.reset(setup.q0.unsqueeze(0).clone())
        assert min(float(v[0]) for v in sim.clearances().values()) > float(cfg.exp.clearance_margin)
    finally:
        sim.close()
    from stess_torch.sim.bullet_self_collision import MeshSelfContacts

    contacts = MeshSelfContacts(robot)
    try:
        assert contacts.touching(setup.q0) == []    # nor touching itself
    finally:
        contacts.close()
    assert not robot.home_given and robot.tcp_offset.abs().max() == 0   # the TCP is the end link's origin
    lo, hi = robot.q_lower, robot.q_upper
    assert bool(((setup.q0 - lo) / (hi - lo)).clamp(max=1).ge(0.1 - 1e-9).all())
    assert bool(((hi - setup.q0) / (hi - lo)).ge(0.1 - 1e-9).all())
    # the start is the experiment's own, the same each time: it is not recorded, every process chooses it again
    from stess_torch.experiments.reach import build_reach
    assert torch.equal(build_reach(cfg.exp, robot).q0, setup.q0)


def test_an_arm_with_its_own_q_home_keeps_it():
    from stess_torch.experiments.reach import build_reach

    robot = Robot.load("iiwa")
    with initialize_config_module("stess_torch.conf", version_base="1.3"):
        cfg = compose("config", overrides=["robot=iiwa", "exp=reach2d_plane"])
    assert torch.equal(build_reach(cfg.exp, robot).q0, robot.q_home)


def test_the_remaining_start_errors_name_robot_q_home(tmp_path):
    from stess_torch.experiments.reach import build_reach
    from stess_torch.runs.factories import make_robot

    cfg = urdf_config(*KUKA, "reach3d_avoid", "exp.geometry_robot=null")
    with pytest.raises(StessError, match=r"robot\.q_home"):
        build_reach(cfg.exp, make_robot(cfg.robot))


# ---- item 3: a robot=urdf run replays and views ----------------------------------------------------

def test_a_urdf_run_replays_from_its_scene_json(kuka_plane, tmp_path):
    from stess_torch.cli.replay import replay_robot
    from stess_torch.experiments.reach import build_reach
    from stess_torch.sim.scene import Scene

    robot, cfg, setup = kuka_plane
    path = setup.scene.to_json(tmp_path / "scene.json", robot)
    scene = Scene.from_json(path)
    again = replay_robot(cfg, scene)
    assert scene.built_in is False and scene.urdf_sha256 and scene.q_home is None
    assert again.joint_names == robot.joint_names and not again.home_given
    assert torch.equal(build_reach(cfg.exp, again).q0, setup.q0)    # the same start, chosen again


def test_the_pybullet_data_panda_by_urdf_is_not_the_built_in_panda(tmp_path):
    """Its URDF is named "panda" too: the run's config and scene.json, not the name, say which robot ran."""
    from stess_torch.cli.replay import replay_robot
    from stess_torch.runs.factories import make_robot
    from stess_torch.sim.scene import Scene

    urdf = DATA / "franka_panda" / "panda.urdf"
    cfg = urdf_config(urdf, "panda_hand", "reach3d_avoid")
    robot = make_robot(cfg.robot)
    assert robot.name == "panda"
    data = Scene(robot.name).to_dict(robot)
    again = replay_robot(cfg, Scene.from_dict(data))
    assert data["robot"]["built_in"] is False
    assert again.ee_link == "panda_hand" and not again.home_given
    built_in = Robot.load("panda")
    assert Scene(built_in.name).to_dict(built_in)["robot"].get("built_in") is None   # as before: no new keys


def test_a_replay_refuses_another_or_an_edited_urdf(tmp_path):
    from stess_torch.cli.replay import replay_robot
    from stess_torch.sim.scene import Scene

    (tmp_path / "cube.obj").write_text(CUBE_OBJ)
    urdf = tmp_path / "arm.urdf"
    urdf.write_text(arm_urdf("cube.obj"))
    cfg = urdf_config(urdf, "arm", "reach3d_avoid")
    robot = Robot.from_urdf(urdf, "arm", name="arm")
    scene = Scene.from_dict(Scene("arm").to_dict(robot))
    assert replay_robot(cfg, scene).joint_names == ["j1"]
    other = tmp_path / "other.urdf"
    shutil.copy(urdf, other)
    with pytest.raises(InputError, match="robot.urdf="):
        replay_robot(urdf_config(other, "arm", "reach3d_avoid"), scene)
    with pytest.raises(InputError, match="end link"):
        replay_robot(urdf_config(urdf, "base", "reach3d_avoid"), scene)
    urdf.write_text(arm_urdf("cube.obj", upper=0.5))
    with pytest.raises(InputError, match="changed since the run"):
        replay_robot(cfg, scene)


def box_dae(unit: float, primitive: str) -> str:
    """A 10 x 4 x 2 box (in the file's units), its node moved 10 along x and turned 30 degrees about z."""
    v = [(x, y, z) for x in (-5, 5) for y in (-2, 2) for z in (-1, 1)]
    quads = [(0, 1, 3, 2), (4, 6, 7, 5), (0, 4, 5, 1), (2, 3, 7, 6), (0, 2, 6, 4), (1, 5, 7, 3)]
    if primitive == "polylist":
        prim = (f'<polylist count="6"><input semantic="VERTEX" source="#box-verts" offset="0"/>'
                f'<vcount>{" ".join("4" for _ in quads)}</vcount><p>{" ".join(str(i) for q in quads for i in q)}</p>'
                "</polylist>")
    else:
        tris = " ".join(str(i) for q in quads for i in (q[0], q[1], q[2], q[0], q[2], q[3]))
        prim = (f'<triangles count="12"><input semantic="VERTEX" source="#box-verts" offset="0"/><p>{tris}</p>'
                "</triangles>")
    return f"""<?xml version="1.0" encoding="utf-8"?>
<COLLADA xmlns="http://www.collada.org/2005/11/COLLADASchema" version="1.4.1">
 <asset><unit meter="{unit}"/><up_axis>Z_UP</up_axis></asset>
 <library_geometries><geometry id="box-mesh"><mesh>
  <source id="box-pos"><float_array id="box-arr" count="24">{" ".join(str(c) for p in v for c in p)}</float_array>
   <technique_common><accessor source="#box-arr" count="8" stride="3">
    <param name="X" type="float"/><param name="Y" type="float"/><param name="Z" type="float"/></accessor>
   </technique_common></source>
  <vertices id="box-verts"><input semantic="POSITION" source="#box-pos"/></vertices>
  {prim}
 </mesh></geometry></library_geometries>
 <library_visual_scenes><visual_scene id="s"><node id="n"><translate>10 0 0</translate><rotate>0 0 1 30</rotate>
  <instance_geometry url="#box-mesh"/></node></visual_scene></library_visual_scenes>
 <scene><instance_visual_scene url="#s"/></scene>
</COLLADA>
"""


@pytest.mark.parametrize("primitive", ["triangles", "polylist"])
def test_a_collada_mesh_is_read_where_pybullet_collides_it(tmp_path, primitive):
    """No pycollada needed; node transform and unit applied as PyBullet's URDF importer applies them."""
    import numpy as np
    import pybullet as pb

    from stess_torch.robot.spheres.collada import read_collada

    dae = tmp_path / "box.dae"
    dae.write_text(box_dae(0.01, primitive))
    ours = np.concatenate([t.reshape(-1, 3) for t in read_collada(dae)])
    urdf = tmp_path / "box.urdf"
    urdf.write_text('<robot name="r"><link name="a"><collision><geometry><mesh filename="box.dae"/></geometry>'
                    '</collision></link></robot>')
    cid = pb.connect(pb.DIRECT)
    try:
        body = pb.loadURDF(str(urdf), useFixedBase=True, physicsClientId=cid)
        lo, hi = (np.array(v) for v in pb.getAABB(body, -1, physicsClientId=cid))
    finally:
        pb.disconnect(physicsClientId=cid)
    # PyBullet's AABB is the hull's grown by its collision margin (2 mm here)
    assert np.allclose(ours.min(0) - 0.002, lo, atol=2e-4) and np.allclose(ours.max(0) + 0.002, hi, atol=2e-4)
    # and a URDF arm with that mesh behind package:// gets spheres fitted to it
    write_package(tmp_path / "pkgs")
    shutil.copy(dae, tmp_path / "pkgs" / "my_arm_description" / "meshes" / "box.dae")
    arm = tmp_path / "arm.urdf"
    arm.write_text(arm_urdf("package://my_arm_description/meshes/box.dae"))
    spheres = Robot.from_urdf(arm, "arm", package_dirs=[tmp_path / "pkgs"]).collision_spheres
    centers = torch.stack([torch.as_tensor(s.center, dtype=torch.float64) for s in spheres])
    assert float(centers[:, 0].mean()) == pytest.approx(0.1, abs=0.03)   # the node's translation, in metres


def test_an_unreadable_collada_mesh_names_the_file(tmp_path):
    (tmp_path / "bad.dae").write_text("<COLLADA><library_geometries><geometry id='g'><mesh>"
                                      "<triangles><input semantic='VERTEX' source='#v'/><p>0 1 2</p></triangles>"
                                      "</mesh></geometry></library_geometries></COLLADA>")
    urdf = tmp_path / "arm.urdf"
    urdf.write_text(arm_urdf("bad.dae"))
    with pytest.raises(StessError, match="bad.dae"):
        Robot.from_urdf(urdf, "arm")
