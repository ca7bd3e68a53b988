"""Dump every task's rows and bounds, the step's q̇, the exploring policy's active kernel and one gradient
through a differentiable step for 200 random q (torch/auto FK, YuMi/Panda, B=1/3, reach3d_avoid and
reach2d_plane) to an .npz; run it in two checkouts and compare the files byte for byte (the unit-level
twin of check_bitwise.py: it sees signed zeros and NaN payloads, which np.array_equal does not).

    PYTHONPATH=/path/to/base python scripts/dump_step_rows.py /tmp/base.npz
    PYTHONPATH=.             python scripts/dump_step_rows.py /tmp/new.npz
    python scripts/dump_step_rows.py --compare /tmp/base.npz /tmp/new.npz
"""

from __future__ import annotations

import sys

import numpy as np
import torch


def dump(path: str) -> None:
    from stess_torch.runs.config import compose_config
    from stess_torch.experiments.reach import build_reach
    from stess_torch.experiments.rollout import ExploringCommand
    from stess_torch.policies.rbf import RBFPolicy
    from stess_torch.robot import Robot

    torch.set_num_threads(1)
    out = {}
    g = torch.Generator().manual_seed(1)
    for exp in ["reach3d_avoid", "reach2d_plane"]:
        for mode in ["torch", "auto"]:
            for rname in ["yumi_right", "panda"]:
                cfg = compose_config([f"exp={exp}", "sim=kinematic"] + ([] if rname == "yumi_right" else [f"robot={rname}"]))
                robot = Robot.load(rname).use_kinematics(mode)
                setup = build_reach(cfg.exp, robot, solver="daqp")
                h = setup.hierarchy
                policy = RBFPolicy(setup.kernel_centers.to(torch.float64), setup.out_dim)
                with torch.no_grad():
                    policy.set_flat(0.05 * torch.randn(policy.n_params, generator=g, dtype=torch.float64))
                for B in (1, 3):
                    base = policy.get_flat().unsqueeze(0).expand(B, -1).clone()
                    noise = 0.05 * torch.randn(base.shape, generator=g, dtype=torch.float64)
                    cmd = ExploringCommand(policy, base, noise)
                    h.task("move").dynamics.set_policy(cmd)
                    for k in range(25):
                        q = setup.q0 + 0.6 * torch.randn(B, robot.n_dof, generator=g, dtype=torch.float64)
                        q = torch.maximum(torch.minimum(q, robot.q_upper), robot.q_lower)
                        tag = f"{exp}/{mode}/{rname}/B{B}/{k}"
                        st = h.step(q)
                        out[tag + "/qdot"] = st.qdot.numpy()
                        for name, r in st.rows.items():
                            out[f"{tag}/{name}/e"], out[f"{tag}/{name}/J"] = r.e.numpy(), r.J.numpy()
                            out[f"{tag}/{name}/lo"], out[f"{tag}/{name}/hi"] = r.e_lower.numpy(), r.e_upper.numpy()
                        with torch.inference_mode():
                            kin = robot.kinematics(q)
                            for lvl in h.levels:
                                for t in lvl:
                                    _, lo, up = t.compute(kin)
                                    out[f"{tag}/{t.name}/L"], out[f"{tag}/{t.name}/U"] = lo.numpy(), up.numpy()
                        out[tag + "/active"] = cmd.active[-1].numpy()
                if mode == "torch":   # the differentiable path: d(loss)/dq and d(loss)/dθ through one step
                    h.differentiable = True
                    h.task("move").dynamics.set_policy(policy)
                    q = (setup.q0 + 0.3 * torch.randn(2, robot.n_dof, generator=g, dtype=torch.float64)).requires_grad_()
                    policy.zero_grad()
                    st = h.step(q)
                    ((st.qdot ** 2).sum() + st.kinematics.ee_position().sum()).backward()
                    out[f"{exp}/{rname}/grad_q"] = q.grad.numpy()
                    out[f"{exp}/{rname}/grad_w"] = policy.weights.grad.numpy()
                    h.differentiable = False
    np.savez(path, **out)
    print(f"{len(out)} arrays -> {path}")


def compare(a_path: str, b_path: str) -> int:
    a, b = np.load(a_path), np.load(b_path)
    if sorted(a.files) != sorted(b.files):
        print("different keys:", sorted(set(a.files) ^ set(b.files))[:10])
        return 1
    bad = [k for k in a.files if a[k].shape != b[k].shape or a[k].dtype != b[k].dtype or a[k].tobytes() != b[k].tobytes()]
    print(f"{len(a.files)} arrays, {len(bad)} differ in bytes{': ' + ', '.join(bad[:10]) if bad else ''}")
    return 1 if bad else 0


if __name__ == "__main__":
    if sys.argv[1:2] == ["--compare"]:
        sys.exit(compare(sys.argv[2], sys.argv[3]))
    dump(sys.argv[1])
