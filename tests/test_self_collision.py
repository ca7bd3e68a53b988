"""SelfClearance: which pairs, its rows against the sphere geometry, its Jacobian against finite differences."""

import math

import pytest
import torch

import stess_torch as st
from stess_torch.tasks.self_collision import _adjacent, self_collision_pairs


@pytest.fixture(scope="module", params=["panda", "iiwa", "yumi_right"])
def robot(request):
    return st.Robot.load(request.param)


def test_pairs_skip_adjacent_links_and_guard_overlaps_at_home(robot):
    pairs, spairs = self_collision_pairs(robot, margin=0.0)
    S, adj = robot.collision_spheres, _adjacent(robot)
    assert len(pairs) > 10 and len(spairs) > 0
    for a, b in pairs.tolist():
        assert S[a].link != S[b].link and frozenset((S[a].link, S[b].link)) not in adj
    task = st.SelfClearance.for_robot(robot, margin=0.01)
    e = task.compute(robot.kinematics(robot.q_home)).e
    # every kept row is met at home: a pair clear there by at least its margin, one closer (or
    # overlapping, as the fitted spheres of the Panda's and iiwa's wrist pairs do) by a margin below
    # its home clearance; the overlapping ones are guarded, not left out
    assert bool((e[0] > task.margins).all())
    overlap = task.home < 0
    assert bool((task.margins[overlap] < task.home[overlap]).all())
    if robot.name in ("panda", "iiwa"):
        assert int(overlap.sum()) > 0
    # the rows are the sphere geometry itself: recompute one pair by hand
    c = robot.kinematics(robot.q_home).sphere_centers()
    a, b = pairs[0].tolist()
    ref = (c[a] - c[b]).norm() - S[a].radius - S[b].radius
    assert float(e[0, 0]) == pytest.approx(float(ref), abs=1e-12)


def test_compiled_contacts_count_what_torch_counts(robot):
    """contacts(compiled=True) counts the same pairs bit for bit: on draws over the joint box (many
    contacts) and on pairs placed at their limit to within rounding (the recount in torch decides)."""
    task = st.SelfClearance.for_robot(robot)
    lo, hi = robot.q_lower.clamp(min=-math.pi), robot.q_upper.clamp(max=math.pi)
    u = torch.rand(300, robot.n_dof, generator=torch.Generator().manual_seed(3), dtype=torch.float64)
    c = robot.kinematics(lo + u * (hi - lo)).sphere_centers()
    ref = task.contacts(c)
    assert int((ref > 0).sum()) > 50
    assert torch.equal(task.contacts(c, compiled=True), ref)
    # row 0's spheres moved to exactly their limit apart, and a few ulps either side
    a, b = task.pairs[0].tolist()
    rsum = task.radii[a] + task.radii[b]
    lim = float(task.home_floor()[0]) - 1e-6
    home = robot.kinematics(robot.q_home.unsqueeze(0)).sphere_centers()
    u_dir = torch.tensor([0.6, 0.0, 0.8], dtype=torch.float64)
    placed = home.repeat(21, 1, 1)
    for k, eps in enumerate(torch.linspace(-1e-14, 1e-14, 21).tolist()):
        placed[k, b] = placed[k, a] + u_dir * (rsum + lim + eps)
    ref = task.contacts(placed)
    assert int(ref.max() - ref.min()) == 1   # row 0 counts in some placements, not in others
    assert torch.equal(task.contacts(placed, compiled=True), ref)


def test_jacobian_matches_finite_differences(robot):
    task = st.SelfClearance.for_robot(robot, margin=0.01)
    g = torch.Generator().manual_seed(0)
    lo, hi = robot.q_lower.clamp(min=-math.pi), robot.q_upper.clamp(max=math.pi)
    q = lo + (0.1 + 0.8 * torch.rand(3, robot.n_dof, generator=g, dtype=torch.float64)) * (hi - lo)
    rows = task.compute(robot.kinematics(q))
    eps = 1e-6
    for j in range(robot.n_dof):
        dq = torch.zeros_like(q)
        dq[:, j] = eps
        fd = (task.compute(robot.kinematics(q + dq)).e - task.compute(robot.kinematics(q - dq)).e) / (2 * eps)
        assert torch.allclose(rows.J[..., j], fd, atol=1e-7), j


def test_the_level_keeps_a_folding_arm_clear():
    """Drive the Panda's hand behind its own shoulder: with the self level the spheres stay apart and PyBullet
    (the URDF's meshes, self-collision on) sees no self-contact; without it the spheres and the meshes meet."""
    robot = st.Robot.load("panda")
    reach = st.Task("reach", st.PointPosition([-0.1, 0.0, 0.3]), st.FirstOrder(3.0))
    task = st.SelfClearance.for_robot(robot, margin=0.01)
    worst, contacts, kin_contacts = {}, {}, {}
    for on in (True, False):
        h = st.TaskHierarchy(robot, [*st.safety_tasks(robot, self_collision=on), reach])
        ksim = st.KinematicSim(robot, st.Scene(robot.name), dt=0.01)
        with st.BulletSim(robot, st.Scene(robot.name), dt=0.01, self_collision=True) as sim:
            q = sim.reset(robot.q_home.unsqueeze(0))
            ksim.reset(q)
            low, n, nk = math.inf, 0, 0
            for _ in range(200):
                step = h.step(q)
                q = sim.step(step.qdot)
                ksim.reset(q)
                rows = task.compute(robot.kinematics(q))
                low = min(low, float((rows.e - rows.e_lower).min()))   # each row past its own margin
                n += int(sim.self_contacts()[0])
                nk += int(ksim.self_contacts()[0])
        worst[on], contacts[on], kin_contacts[on] = low, n, nk
    assert worst[True] >= -1e-3 and contacts[True] == 0 and kin_contacts[True] == 0, (worst, contacts)
    assert worst[False] < -0.01 and kin_contacts[False] > 0, (worst, kin_contacts)
    assert contacts[False] > 0, contacts          # PyBullet's meshes meet too: the spheres did not invent it


def _yumi_body_clearance(robot, q):
    """(B,) smallest clearance of the YuMi's arm spheres (not the first link's, which sits on the body) to
    the two torso boxes as the URDF's <visual> elements write them (body frame 0.1 m above the base)."""
    boxes = [st.Box([-0.07, 0.0, 0.28], [0.13, 0.17, 0.18]), st.Box([-0.02, 0.0, 0.50], [0.08, 0.08, 0.04])]
    c = robot.kinematics(q).sphere_centers()
    arm = torch.tensor([s.link != "yumi_link_1_r" for s in robot.collision_spheres])
    d = torch.stack([b.signed_distance(c) - robot.sphere_radii for b in boxes]).min(dim=0).values
    return d[:, arm].min(dim=1).values


def test_bullet_counts_the_yumi_striking_its_own_torso():
    """The YuMi's torso has no <collision> in the URDF (it rests on the table), yet the self level keeps the
    arm off it: PyBullet must see it too. At home nothing counts (the wrist and gripper spheres that overlap by
    construction are left out); a pose with an arm sphere 1 cm inside a torso box counts, one clear does not."""
    robot = st.Robot.load("yumi_right")
    g = torch.Generator().manual_seed(0)
    lo, hi = robot.q_lower, robot.q_upper
    q = lo + torch.rand(4000, robot.n_dof, generator=g, dtype=torch.float64) * (hi - lo)
    d = _yumi_body_clearance(robot, q)
    arm_arm = st.SelfClearance.for_robot(robot)
    arm_free = (arm_arm.distances(robot.kinematics(q).sphere_centers())[:, : len(arm_arm.pairs)] > 0.01).all(dim=1)
    inside = q[(d < -0.01) & arm_free][:1]
    clear = q[(d > 0.02) & arm_free][:1]
    assert len(inside) and len(clear)
    with st.BulletSim(robot, st.Scene(robot.name), dt=0.01, self_collision=True) as sim:
        for q0, hits in ((robot.q_home.unsqueeze(0), False), (clear, False), (inside, True)):
            sim.reset(q0)
            sim.step(torch.zeros(1, robot.n_dof))
            assert (int(sim.self_contacts()[0]) > 0) == hits, (q0, hits)


def test_compiled_contacts_name_an_extension_built_before_near_pairs(monkeypatch):
    import types

    from stess_torch.envs.cost import SafetyCost
    from stess_torch.errors import InputError

    robot = st.Robot.load("yumi_right").use_kinematics("torch")   # the stand-in below has no rows to compute
    old = types.ModuleType("stess_torch.robot.kinematics._clearance")   # an old build: no near_pairs
    monkeypatch.setitem(__import__("sys").modules, "stess_torch.robot.kinematics._clearance", old)
    with pytest.raises(InputError, match="near_pairs.*rebuild it"):
        SafetyCost(robot, 0.01, compiled=True)
    task = st.SelfClearance.for_robot(robot)
    with pytest.raises(InputError, match="contacts.*near_pairs"):
        task.contacts(robot.kinematics(robot.q_home.unsqueeze(0)).sphere_centers(), compiled=True)
