"""Fitted collision spheres against the collision meshes, per robot: docs/results/spheres.md.

    python scripts/sphere_report.py [--spheres-per-link 3 4 6] [--samples 200000]
    python scripts/sphere_report.py --robots panda --spheres-per-link 3 --max-excess 0.03 0.02

``--max-excess``: one more row per tolerance (``FitOptions(max_excess=...)``) for each robot that has a fit.

For each robot: the spheres per link and in all; over-coverage = Σ union volume of a link's
spheres / Σ volume of what PyBullet collides for that link (the convex hull of each mesh
object: these collision meshes are not watertight, so their own volume is undefined); the
worst distance by which a surface point (``--samples`` per link) lies outside the spheres.
The hand-typed panda/iiwa tables (stess_torch/robot/known.py, HAND_SPHERES) are measured the same way.
"""

from __future__ import annotations

import argparse
import xml.etree.ElementTree as ET

import numpy as np
import trimesh

from stess_torch.robot.known import HAND_SPHERES, KNOWN_ROBOTS
from stess_torch.robot.spheres import (
    FitOptions,
    fit_link_spheres,
    has_fittable_geometry,
    link_geometry,
    outside_distance,
    union_volume,
)


def measure(urdf, table: dict, samples: int) -> dict:
    """Totals over the links of ``table`` ({link: spheres}) that have fittable geometry."""
    root = ET.parse(urdf).getroot()
    n = vol_u = vol_h = 0.0
    worst, worst_link, worst_hull = -np.inf, None, -np.inf
    for link in root.findall("link"):
        spheres = table.get(link.get("name"))
        if not spheres or not has_fittable_geometry(link):
            continue
        geo = link_geometry(urdf, link, 0.02)
        pts = np.concatenate([trimesh.sample.sample_surface(m, samples, seed=0)[0] for m in geo.meshes])
        d = float(outside_distance(pts, spheres).max())
        hull_pts = [trimesh.sample.sample_surface(h, samples, seed=0)[0] for h in geo.hulls]
        if hull_pts:
            worst_hull = max(worst_hull, float(outside_distance(np.concatenate(hull_pts), spheres).max()))
        if d > worst:
            worst, worst_link = d, link.get("name")
        n += len(spheres)
        vol_u += union_volume(spheres, samples, seed=0)
        vol_h += sum(h.volume for h in geo.hulls) if geo.hulls else sum(m.volume for m in geo.meshes)
    return dict(spheres=int(n), over=vol_u / vol_h, worst=worst, worst_link=worst_link, worst_hull=worst_hull)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--spheres-per-link", type=int, nargs="+", default=[3, 4, 6])
    ap.add_argument("--samples", type=int, default=200_000)
    ap.add_argument("--max-excess", type=float, nargs="*", default=[], help="tolerances (m), one row each")
    ap.add_argument("--robots", nargs="+", default=["panda", "iiwa", "yumi_right"])
    args = ap.parse_args()
    print("| robot | spheres | spheres per link (knob) | over-coverage | worst outside the mesh surface (mm) "
          "| worst outside the hulls PyBullet collides (mm) |")
    print("|---|---|---|---|---|---|")
    for name in args.robots:
        urdf = KNOWN_ROBOTS[name]["urdf"]()
        root = ET.parse(urdf).getroot()
        if name in HAND_SPHERES:
            m = measure(urdf, HAND_SPHERES[name], args.samples)
            print(f"| {name} | {m['spheres']} | hand table | {m['over']:.2f} "
                  f"| {1000 * m['worst']:.1f} ({m['worst_link']}) | {1000 * m['worst_hull']:.1f} |")
        settings = [(k, FitOptions(spheres_per_link=k)) for k in args.spheres_per_link] + \
                   [(f"max_excess={x}", FitOptions(max_excess=x)) for x in args.max_excess]
        for k, opts in settings if name in HAND_SPHERES else [(None, FitOptions())]:
            table = {lk.get("name"): fit_link_spheres(urdf, lk.get("name"), opts)
                     for lk in root.findall("link") if lk.findall("collision")
                     and lk.get("name") not in ("panda_link0", "lbr_iiwa_link_0")}   # static bases get none
            if k is None:   # YuMi: URDF spheres only; its "mesh" is those spheres, nothing to compare
                print(f"| {name} | {sum(map(len, table.values()))} | URDF spheres (nothing to fit) | 1 | 0 | – |")
                continue
            m = measure(urdf, table, args.samples)
            print(f"| {name} | {m['spheres']} | {k} | {m['over']:.2f} | {1000 * m['worst']:.3f} "
                  f"| {1000 * m['worst_hull']:.3f} |", flush=True)


if __name__ == "__main__":
    main()
