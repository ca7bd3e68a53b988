"""Fitted collision spheres against the collision geometry itself: surface samples, analytic primitives, hulls."""

import math
import shutil
import xml.etree.ElementTree as ET
from pathlib import Path

import numpy as np
import pytest
import trimesh

from stess_torch.errors import InputError
from stess_torch.robot import KNOWN_ROBOTS, Robot
from stess_torch.robot.known import HAND_SPHERES
from stess_torch.robot.spheres import FitOptions, fit_link_spheres, outside_distance, union_volume

N = 100_000          # surface samples per link


def origin(col):
    """The <collision> origin as (4,4), written out here (independent of stess_torch.robot.spheres)."""
    o = col.find("origin")
    xyz = [float(v) for v in o.get("xyz", "0 0 0").split()] if o is not None else [0, 0, 0]
    rpy = [float(v) for v in o.get("rpy", "0 0 0").split()] if o is not None else [0, 0, 0]
    T = trimesh.transformations.euler_matrix(*rpy, axes="sxyz")   # fixed-axis x, y, z: URDF's rpy
    T[:3, 3] = xyz
    return T


def surface_points(urdf: Path, link: ET.Element, n: int = N, seed: int = 0) -> np.ndarray:
    """n points on each collision geometry of the link (link frame), and on each mesh's convex hull."""
    pts = []
    for col in link.findall("collision"):
        g = next(iter(col.find("geometry")))
        if g.tag == "mesh":
            mesh = trimesh.load(urdf.parent / g.get("filename").replace("package://", ""), force="mesh")
            mesh.apply_transform(origin(col))
            pts += [trimesh.sample.sample_surface(m, n, seed=seed)[0] for m in (mesh, mesh.convex_hull)]
        elif g.tag == "sphere":
            u = np.random.default_rng(seed).normal(size=(n, 3))
            pts.append(origin(col)[:3, 3] + float(g.get("radius")) * u / np.linalg.norm(u, axis=1, keepdims=True))
    return np.concatenate(pts)


def moving_links(name):
    urdf = Path(KNOWN_ROBOTS[name]["urdf"]())
    static = {"panda_link0", "lbr_iiwa_link_0", "yumi_base_link", "yumi_body"}
    return urdf, [lk for lk in ET.parse(urdf).getroot().findall("link")
                  if lk.findall("collision") and lk.get("name") not in static]


@pytest.mark.parametrize("name", ["panda", "iiwa", "yumi_right"])
def test_fitted_spheres_enclose_every_surface_sample(name):
    urdf, links = moving_links(name)
    robot = Robot.load(name)
    for link in links:
        spheres = fit_link_spheres(urdf, link.get("name"))
        d = outside_distance(surface_points(urdf, link), spheres)
        assert d.max() <= 1e-9, (name, link.get("name"), float(d.max()))
        on_robot = [(s.center.tolist(), s.radius) for s in robot.collision_spheres if s.link == link.get("name")]
        if link.get("name") not in ("panda_leftfinger", "panda_rightfinger"):   # those are moved onto panda_hand
            assert on_robot[:len(spheres)] == [(list(c), r) for c, r in spheres][:len(on_robot)]
    assert len(robot.collision_spheres) == sum(len(fit_link_spheres(urdf, lk.get("name"))) for lk in links)


def hand_table_figures(name):
    urdf, links = moving_links(name)
    worst, vol_hand, vol_fit, n_fit = {}, 0.0, 0.0, 0
    for link in links:
        table = HAND_SPHERES[name][link.get("name")]
        fitted = fit_link_spheres(urdf, link.get("name"))
        worst[link.get("name")] = float(outside_distance(surface_points(urdf, link), table).max())
        vol_hand += union_volume(table, 100_000)
        vol_fit += union_volume(fitted, 100_000)
        n_fit += len(fitted)
    return worst, vol_hand, vol_fit, n_fit


@pytest.mark.parametrize("name", ["panda", "iiwa"])
def test_hand_tables_miss_the_surface_where_the_fit_does_not(name):
    worst, vol_hand, vol_fit, n_fit = hand_table_figures(name)
    n_hand = sum(map(len, HAND_SPHERES[name].values()))
    print(f"{name}: hand {n_hand} spheres, worst outside {1000 * max(worst.values()):.1f} mm "
          f"({max(worst, key=worst.get)}); fitted {n_fit} spheres; union volume fitted/hand {vol_fit / vol_hand:.2f}")
    if name == "panda":   # the 76 mm problem: vertices inside, long faces outside
        assert worst["panda_link5"] == pytest.approx(0.0764, abs=0.002)
    assert max(worst.values()) > 0.003          # the hand tables leave surface out, on both arms
    assert 1.0 < vol_fit / vol_hand < 2.5       # the fit pays for enclosing the surface with some volume


def test_fit_is_deterministic_and_cached_by_content(tmp_path, monkeypatch):
    monkeypatch.setenv("STESS_TORCH_CACHE", str(tmp_path / "cache"))
    src = Path(KNOWN_ROBOTS["panda"]["urdf"]()).parent
    shutil.copy(src / "panda.urdf", tmp_path / "panda.urdf")
    (tmp_path / "meshes" / "collision").mkdir(parents=True)
    mesh = tmp_path / "meshes" / "collision" / "link7.obj"
    shutil.copy(src / "meshes" / "collision" / "link7.obj", mesh)
    urdf = tmp_path / "panda.urdf"
    a = fit_link_spheres(urdf, "panda_link7", cache=False)
    assert fit_link_spheres(urdf, "panda_link7", cache=False) == a
    assert fit_link_spheres(urdf, "panda_link7") == a                        # fits and stores
    assert len(list((tmp_path / "cache" / "spheres").glob("*.json"))) == 1
    assert fit_link_spheres(urdf, "panda_link7") == a                        # read back
    # the same file name with other contents: a new key, not the stale entry
    lines = [" ".join(["v", *(f"{2 * float(x)}" for x in ln.split()[1:4])]) if ln.startswith("v ") else ln
             for ln in mesh.read_text().splitlines()]
    mesh.write_text("\n".join(lines) + "\n")
    b = fit_link_spheres(urdf, "panda_link7")
    assert len(list((tmp_path / "cache" / "spheres").glob("*.json"))) == 2
    assert max(r for _, r in b) > 1.9 * max(r for _, r in a)
    assert len(fit_link_spheres(urdf, "panda_link7", FitOptions(spheres_per_link=2), cache=False)) == 2


def primitive_urdf(tmp_path, geometry: str, rpy="0.3 -0.2 0.5", xyz="0.01 0.02 0.03") -> Path:
    urdf = tmp_path / "prim.urdf"
    urdf.write_text(f"""<robot name="prim"><link name="base"/>
      <link name="arm"><collision><origin xyz="{xyz}" rpy="{rpy}"/><geometry>{geometry}</geometry></collision></link>
      <joint name="j" type="revolute"><parent link="base"/><child link="arm"/><axis xyz="0 0 1"/>
        <limit lower="-1" upper="1" effort="1" velocity="1"/></joint></robot>""")
    return urdf


def test_box_and_cylinder_surfaces_are_enclosed_exactly(tmp_path):
    rng = np.random.default_rng(1)
    T = trimesh.transformations.euler_matrix(0.3, -0.2, 0.5, axes="sxyz")
    T[:3, 3] = [0.01, 0.02, 0.03]
    # the true cylinder, sampled analytically (not a faceted mesh): side and caps
    r, h = 0.05, 0.3
    th, z = rng.uniform(0, 2 * math.pi, N), rng.uniform(-h / 2, h / 2, N)
    side = np.stack([r * np.cos(th), r * np.sin(th), z], axis=1)
    rho, phi = r * np.sqrt(rng.uniform(0, 1, N)), rng.uniform(0, 2 * math.pi, N)
    caps = np.stack([rho * np.cos(phi), rho * np.sin(phi), np.where(rng.uniform(size=N) < 0.5, -h / 2, h / 2)], axis=1)
    rim = np.stack([r * np.cos(th), r * np.sin(th), np.full(N, h / 2)], axis=1)   # the worst place for a polygon
    cyl = np.concatenate([side, caps, rim]) @ T[:3, :3].T + T[:3, 3]
    urdf = primitive_urdf(tmp_path, f'<cylinder radius="{r}" length="{h}"/>')
    spheres = fit_link_spheres(urdf, "arm", cache=False)
    assert outside_distance(cyl, spheres).max() <= 1e-9
    box = trimesh.creation.box(extents=[0.2, 0.1, 0.05], transform=T)
    urdf = primitive_urdf(tmp_path, '<box size="0.2 0.1 0.05"/>')
    spheres = fit_link_spheres(urdf, "arm", cache=False)
    assert outside_distance(trimesh.sample.sample_surface(box, N, seed=2)[0], spheres).max() <= 1e-9
    robot = Robot.from_urdf(urdf, "arm")
    assert [s.radius for s in robot.collision_spheres] == [rr for _, rr in spheres]


# ---- bad input: one line naming the file and the link ------------------------------------------

def test_unreadable_mesh_names_file_and_link(tmp_path):
    (tmp_path / "bad.stl").write_bytes(b"solid nonsense\nthis is no stl\n")
    urdf = primitive_urdf(tmp_path, '<mesh filename="bad.stl"/>')
    with pytest.raises(InputError, match=r"prim.urdf: link 'arm': cannot read collision mesh .*bad.stl") as err:
        Robot.from_urdf(urdf, "arm")
    assert "\n" not in str(err.value)
    urdf = primitive_urdf(tmp_path, '<mesh filename="package://nowhere/missing.obj"/>')
    with pytest.raises(InputError,
                       match=r"prim.urdf: link 'arm': collision mesh 'package://nowhere/missing.obj' not found"):
        Robot.from_urdf(urdf, "arm")


def test_link_without_collision_geometry(tmp_path):
    urdf = primitive_urdf(tmp_path, '<box size="0.1 0.1 0.1"/>')
    with pytest.raises(InputError, match=r"prim.urdf: link 'base' has no collision geometry"):
        fit_link_spheres(urdf, "base")
    with pytest.raises(InputError, match=r"prim.urdf: no link 'hand'"):
        fit_link_spheres(urdf, "hand")


def test_end_link_not_in_urdf_and_no_joint_between(tmp_path):
    urdf = primitive_urdf(tmp_path, '<box size="0.1 0.1 0.1"/>')
    with pytest.raises(InputError, match=r"end_link: unknown link 'hand' in prim.urdf"):
        Robot.from_urdf(urdf, "hand")
    with pytest.raises(InputError, match=r"prim.urdf: no movable joint between base link 'arm' and end link 'arm'"):
        Robot.from_urdf(urdf, "arm", base_link="arm")
    with pytest.raises(InputError, match=r"prim.urdf"):
        Robot.from_urdf(urdf, "base", base_link="arm")    # base below the end link: no chain


def test_cli_robot_urdf_bad_end_link_is_one_line_exit_2(tmp_path):
    import os
    import subprocess
    import sys

    root = Path(__file__).resolve().parents[1]
    urdf = primitive_urdf(tmp_path, '<box size="0.1 0.1 0.1"/>')
    out = subprocess.run([sys.executable, str(root / "scripts" / "train.py"), "exp=reach3d", "robot=urdf",
                          f"robot.urdf={urdf}", "robot.end_link=hand", "sim=kinematic", "trials=1", "progress=false",
                          f"hydra.run.dir={tmp_path / 'run'}"], cwd=root, env=dict(os.environ, PYTHONPATH=str(root)),
                         capture_output=True, text=True, timeout=600, check=False)
    assert out.returncode == 2, out.stderr
    lines = [ln for ln in out.stderr.splitlines() if ln.startswith("error:")]
    assert len(lines) == 1 and "unknown link 'hand' in prim.urdf" in lines[0], out.stderr


def test_max_excess_bounds_how_far_spheres_reach_past_the_hull():
    """The tolerance knob, against the mesh itself: no point of a fitted sphere lies more than max_excess outside
    the convex hull of panda_link5's mesh (trimesh's hull; distance to 300 000 samples of its surface, so up to
    the samples' ~1 mm spacing too far), the spheres still hold the surface, and the default fit reaches farther."""
    from scipy.spatial import cKDTree

    urdf, links = moving_links("panda")
    link = next(lk for lk in links if lk.get("name") == "panda_link5")
    col = link.find("collision")
    mesh = trimesh.load(urdf.parent / col.find("geometry/mesh").get("filename").replace("package://", ""),
                        force="mesh")
    mesh.apply_transform(origin(col))
    hull = mesh.convex_hull
    tree = cKDTree(trimesh.sample.sample_surface(hull, 300_000, seed=0)[0])
    u = np.random.default_rng(0).normal(size=(4000, 3))
    u /= np.linalg.norm(u, axis=1, keepdims=True)

    def reach_out(spheres):   # how far the spheres' surface points get outside the hull
        pts = np.concatenate([np.asarray(c) + r * u for c, r in spheres])
        n, p0 = hull.face_normals, hull.triangles[:, 0]
        outside = pts[(pts @ n.T - (n * p0).sum(1)).max(axis=1) > 0]     # a convex hull: past some face
        return float(tree.query(outside)[0].max()) if len(outside) else 0.0

    default = fit_link_spheres(urdf, "panda_link5", cache=False)
    assert reach_out(default) > 0.035                        # the default reaches ~42 mm past the hull
    for tol in (0.03, 0.02):
        tight = fit_link_spheres(urdf, "panda_link5", FitOptions(max_excess=tol), cache=False)
        assert reach_out(tight) <= tol + 1.5e-3, tol
        assert len(tight) > len(default)
        assert outside_distance(surface_points(urdf, link, n=20_000), tight).max() <= 1e-9
    with pytest.raises(InputError, match="max_excess"):
        FitOptions(max_excess=-0.01)
    with pytest.raises(InputError, match="panda_link5.*max_spheres=8"):
        fit_link_spheres(urdf, "panda_link5", FitOptions(max_excess=0.02, max_spheres=8), cache=False)


def test_robot_config_max_excess_reaches_the_fit_and_bad_values_name_the_key(tmp_path):
    """robot=urdf robot.max_excess=X fits the spheres to that tolerance (the same spheres as FitOptions(max_excess=X)
    on the link itself); a bad value is a ConfigError naming the key."""
    from types import SimpleNamespace

    from hydra import compose, initialize_config_module

    from stess_torch.errors import ConfigError
    from stess_torch.runs.runner import TrialRunner

    urdf = primitive_urdf(tmp_path, '<box size="0.2 0.08 0.08"/>')

    def load(*overrides):
        with initialize_config_module("stess_torch.conf", version_base="1.3"):
            cfg = compose("config", overrides=["robot=urdf", f"robot.urdf={urdf}", "robot.end_link=arm", *overrides])
        return TrialRunner.load_robot(SimpleNamespace(cfg=cfg))

    def spheres(robot):
        return [(tuple(round(float(v), 12) for v in s.center), round(s.radius, 12)) for s in robot.collision_spheres]

    want = fit_link_spheres(urdf, "arm", FitOptions(max_excess=0.02), cache=False)
    got = spheres(load("robot.max_excess=0.02"))
    assert got == [(tuple(round(float(v), 12) for v in c), round(float(r), 12)) for c, r in want]
    assert len(got) != len(spheres(load()))   # the default: spheres_per_link=3
    for bad, key in (("robot.max_excess=-0.01", "max_excess"), ("robot.spheres_per_link=0", "spheres_per_link"),
                     ("robot.spheres_per_link=2.5", "spheres_per_link")):
        with pytest.raises(ConfigError, match=rf"robot\.{key}"):
            load(bad)
