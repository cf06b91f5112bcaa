"""Generate the 23-DoF Franka Panda + Allegro right hand description from `example-robot-data`.

Writes, into `robots/franka_allegro/`:
  * `franka_allegro.urdf`   one URDF (Pinocchio and yourdfpy load it), meshes as package:// URIs,
                            collision geometry = the fitted spheres below;
  * `collision_spheres.json` the sphere model (link, centre in link frame [m], radius [m]);
  * `SPHERES.md`            per-link report: sphere count, gap, bulge and Hausdorff distance [mm].

Run:  python robots/generate.py   (deterministic; takes about a minute on 2 cores)

Composition: the Panda arm's 7 revolute joints and links `panda_link0..8` are kept; the gripper
(`panda_hand`, `panda_hand_tcp`, both fingers and their joints) is removed. The Allegro right hand's
`palm_link` is mounted on the flange frame `panda_link8` by the fixed joint `allegro_mount`, see
MOUNT_XYZ / MOUNT_RPY. A massless `palm_center` link marks the centre of the palm's inner face.
"""

from __future__ import annotations

import argparse
import copy
import json
import sys
import xml.etree.ElementTree as ET
from pathlib import Path

import numpy as np
import trimesh
from scipy.cluster.vq import kmeans2
from scipy.optimize import least_squares
from scipy.spatial import cKDTree

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))
from dexpour_ti.robot import assets  # noqa: E402

PANDA_URDF = "panda_description/urdf/panda.urdf"
ALLEGRO_URDF = "allegro_hand_description/urdf/allegro_right_hand.urdf"

#: Mount of the Allegro palm on the Panda flange, expressed in `panda_link8` [m, rad].
#: The palm frame's z axis (the direction the fingers point when straight) is the flange's z axis
#: (pointing away from the arm); the palm's inner face normal (the side the fingers close towards)
#: is the flange's +x axis. The palm mesh spans z in [-0.095, 0] in its own frame, so the wrist end
#: of the palm sits flush on the flange.
MOUNT_XYZ = (0.0, 0.0, 0.095)
MOUNT_RPY = (0.0, 0.0, 0.0)
#: Centre of the palm's inner face (+x side of the palm mesh, x = 11.3 mm), in `palm_link` [m].
PALM_CENTER_XYZ = (0.0113, 0.0, -0.0475)

PANDA_DROP_LINKS = {"panda_hand", "panda_hand_tcp", "panda_leftfinger", "panda_rightfinger"}


#: Sphere budget per link: coarse on the arm, >= 2-3 per phalanx, one per fingertip, a palm patch.
NUM_SPHERES: dict[str, int] = {
    **{f"panda_link{i}": n for i, n in enumerate([4, 4, 4, 4, 4, 5, 3, 3])},
    "palm_link": 12,
    **{f"link_{4 * f}.0": 2 for f in range(3)},  # knuckle (abduction) links
    **{f"link_{4 * f + 1}.0": 3 for f in range(3)},  # proximal phalanges
    **{f"link_{4 * f + 2}.0": 3 for f in range(3)},  # middle phalanges
    **{f"link_{4 * f + 3}.0": 2 for f in range(3)},  # distal phalanges (the tip sphere follows)
    **{f"link_{4 * f + 3}.0_tip": 1 for f in range(3)},  # fingertips
    "link_12.0": 3,  # thumb base
    "link_13.0": 2,
    "link_14.0": 3,
    "link_15.0": 2,
    "link_15.0_tip": 1,
}


def link_mesh(link: ET.Element) -> tuple[str, np.ndarray] | None:
    """The mesh to fit for a URDF link: its collision mesh, else its visual mesh; URI and 4x4 origin."""
    for tag in ("collision", "visual"):
        for el in link.findall(tag):
            mesh = el.find("geometry/mesh")
            if mesh is None:
                continue
            org = el.find("origin")
            xyz = [float(x) for x in (org.get("xyz", "0 0 0") if org is not None else "0 0 0").split()]
            rpy = [float(x) for x in (org.get("rpy", "0 0 0") if org is not None else "0 0 0").split()]
            T = trimesh.transformations.euler_matrix(*rpy, axes="sxyz")
            T[:3, 3] = xyz
            return mesh.get("filename"), T
    return None


# ----------------------------------------------------------------------------------------------
# Sphere fitting
# ----------------------------------------------------------------------------------------------


def _fibonacci_sphere(n: int) -> np.ndarray:
    i = np.arange(n) + 0.5
    phi = np.arccos(1.0 - 2.0 * i / n)
    theta = np.pi * (1.0 + 5.0**0.5) * i
    return np.stack([np.cos(theta) * np.sin(phi), np.sin(theta) * np.sin(phi), np.cos(phi)], axis=1)


def _union_sdf(points: np.ndarray, centers: np.ndarray, radii: np.ndarray) -> np.ndarray:
    """Exact signed distance to a union of spheres outside it; -max penetration depth inside."""
    d = np.linalg.norm(points[:, None, :] - centers[None], axis=2) - radii[None]
    return d.min(axis=1)


def _soft_union_sdf(points: np.ndarray, centers: np.ndarray, radii: np.ndarray, tau: float) -> np.ndarray:
    d = np.linalg.norm(points[:, None, :] - centers[None], axis=2) - radii[None]
    m = d.min(axis=1, keepdims=True)
    return (m - tau * np.log(np.exp(-(d - m) / tau).sum(axis=1, keepdims=True)))[:, 0]


def _hull_planes(mesh: trimesh.Trimesh) -> tuple[np.ndarray, np.ndarray]:
    """Outward unit normals and offsets of the convex hull's faces: sdf_hull(p) = max(n . p - d)."""
    hull = mesh.convex_hull
    normals = hull.face_normals
    offsets = np.einsum("ij,ij->i", normals, hull.triangles[:, 0])
    return normals, offsets


def fit_spheres(mesh: trimesh.Trimesh, k: int, seed: int = 0) -> tuple[np.ndarray, np.ndarray]:
    """Fit k spheres whose union surface approximates the mesh surface.

    Initial centres are k-means clusters of interior points, radii the median distance of their
    surface points. (centres, radii) then minimise, in least squares, (a) the soft-min union SDF at
    mesh-surface samples (the union's surface should pass through the mesh's) and (b) how far each
    sphere's surface pokes out of the mesh's convex hull (no bulge), centres inside the bounding box
    and radii in [2 mm, 0.2 m].
    """
    rng = np.random.default_rng(seed)
    solid = mesh if mesh.is_watertight else mesh.convex_hull
    lo, hi = solid.bounds
    cand = rng.uniform(lo, hi, size=(20000, 3))
    interior = cand[solid.contains(cand)][:4000]
    surface, _ = trimesh.sample.sample_surface(mesh, 1500, seed=seed)
    if k == 1:
        centers = interior.mean(axis=0, keepdims=True)
    else:
        centers, _ = kmeans2(interior, k, seed=seed, minit="++")
    dist = np.linalg.norm(surface[:, None] - centers[None], axis=2)
    owner = dist.argmin(axis=1)
    radii = np.array([np.median(dist[owner == i, i]) if np.any(owner == i) else 0.005 for i in range(k)])
    radii = np.clip(radii, 0.0025, 0.19)
    tau = 0.002 * max(float(np.ptp(surface, axis=0).max()), 0.01) / 0.1
    normals, offsets = _hull_planes(mesh)
    dirs = _fibonacci_sphere(48)
    x0 = np.concatenate([centers.ravel(), radii])
    lb = np.concatenate([np.tile(lo, k), np.full(k, 0.002)])
    ub = np.concatenate([np.tile(hi, k), np.full(k, 0.2)])
    x0 = np.clip(x0, lb + 1e-9, ub - 1e-9)
    w_bulge = np.sqrt(len(surface) / (k * len(dirs)))

    def residual(x: np.ndarray) -> np.ndarray:
        c, r = x[: 3 * k].reshape(k, 3), x[3 * k :]
        fit = _soft_union_sdf(surface, c, r, tau)
        shell = (c[:, None, :] + r[:, None, None] * dirs[None]).reshape(-1, 3)
        bulge = np.maximum((shell @ normals.T - offsets[None]).max(axis=1), 0.0)
        return np.concatenate([fit, w_bulge * bulge])

    sol = least_squares(residual, x0, bounds=(lb, ub), x_scale="jac", max_nfev=200 * (k + 1))
    return sol.x[: 3 * k].reshape(k, 3), sol.x[3 * k :]


def fit_quality(mesh: trimesh.Trimesh, centers: np.ndarray, radii: np.ndarray) -> dict[str, float]:
    """Worst distances between the mesh surface and the sphere-union surface [m].

    gap: furthest mesh-surface point outside every sphere; bulge: furthest union-boundary point from
    the mesh surface on the outside (this includes concavities that the spheres fill: joint
    clearance slots, the palm's back cavity); bulge_hull: the same against the mesh's convex hull;
    hausdorff: symmetric Hausdorff distance of the two surfaces.
    """
    surface, _ = trimesh.sample.sample_surface(mesh, 6000, seed=1)
    dirs = _fibonacci_sphere(400)
    shell = (centers[:, None, :] + radii[:, None, None] * dirs[None]).reshape(-1, 3)
    others = np.linalg.norm(shell[:, None] - centers[None], axis=2) - radii[None]
    # keep only shell points not strictly inside another sphere
    inside_other = (others < -1e-6).any(axis=1)
    boundary = shell[~inside_other]
    sdf_mesh = _union_sdf(surface, centers, radii)
    gap = float(max(sdf_mesh.max(), 0.0))
    _, d_b, _ = trimesh.proximity.closest_point(mesh, boundary)
    outside = ~mesh.contains(boundary) if mesh.is_watertight else np.ones(len(boundary), bool)
    bulge = float(d_b[outside].max()) if outside.any() else 0.0
    normals, offsets = _hull_planes(mesh)
    bulge_hull = float(max((boundary @ normals.T - offsets[None]).max(), 0.0))
    d_in, _ = cKDTree(boundary).query(surface[sdf_mesh <= 0]) if np.any(sdf_mesh <= 0) else (np.zeros(1), None)
    hausdorff = float(max(gap, np.max(d_in), d_b.max()))
    return {"gap_m": gap, "bulge_m": bulge, "bulge_hull_m": bulge_hull, "hausdorff_m": hausdorff}


# ----------------------------------------------------------------------------------------------
# URDF composition
# ----------------------------------------------------------------------------------------------


def _fmt(v: tuple[float, ...] | np.ndarray) -> str:
    return " ".join(f"{float(x):.9g}" for x in v)


def repair_inertia(inertia: np.ndarray) -> tuple[np.ndarray, bool]:
    """The nearest (Frobenius) inertia tensor whose principal moments satisfy the triangle inequality.

    A physical body has I1 + I2 >= I3 for its principal moments. When violated by e = I3 - I1 - I2 > 0,
    the moments move by e/3 along (1, 1, -1) (the closest point of the valid cone), principal axes kept.
    """
    w, v = np.linalg.eigh(inertia)
    excess = w[2] - w[0] - w[1]
    if excess <= 0 and w[0] > 0:
        return inertia, False
    w = w + np.array([1.0, 1.0, -1.0]) * max(excess, 0.0) / 3.0
    return v @ np.diag(w) @ v.T, True


def _repair_link_inertia(link: ET.Element) -> str | None:
    el = link.find("inertial/inertia")
    if el is None:
        return None
    keys = ("ixx", "ixy", "ixz", "iyy", "iyz", "izz")
    ixx, ixy, ixz, iyy, iyz, izz = (float(el.get(k, "0")) for k in keys)
    inertia = np.array([[ixx, ixy, ixz], [ixy, iyy, iyz], [ixz, iyz, izz]])
    if not inertia.any():
        return None
    fixed, changed = repair_inertia(inertia)
    if not changed:
        return None
    for k, (i, j) in zip(keys, [(0, 0), (0, 1), (0, 2), (1, 1), (1, 2), (2, 2)]):
        el.set(k, f"{fixed[i, j]:.9g}")
    return link.get("name")


def compose_urdf(spheres: dict[str, list[tuple[list[float], float]]]) -> ET.ElementTree:
    """One <robot> with the Panda arm, the Allegro right hand on its flange and sphere collisions."""
    panda = ET.parse(assets.erd_robot_file(PANDA_URDF)).getroot()
    allegro = ET.parse(assets.erd_robot_file(ALLEGRO_URDF)).getroot()
    robot = ET.Element("robot", {"name": "franka_allegro"})
    robot.append(ET.Comment(" Generated by robots/generate.py from example-robot-data; do not edit by hand. "))
    for el in panda:
        if el.tag == "link" and el.get("name") in PANDA_DROP_LINKS:
            continue
        if el.tag == "joint" and el.find("child").get("link") in PANDA_DROP_LINKS:
            continue
        if el.tag in ("link", "joint"):
            robot.append(copy.deepcopy(el))
    robot.append(ET.Comment(" Allegro right hand, mounted on the Panda flange "))
    mount = ET.SubElement(robot, "joint", {"name": "allegro_mount", "type": "fixed"})
    ET.SubElement(mount, "parent", {"link": "panda_link8"})
    ET.SubElement(mount, "child", {"link": "palm_link"})
    ET.SubElement(mount, "origin", {"xyz": _fmt(MOUNT_XYZ), "rpy": _fmt(MOUNT_RPY)})
    for el in allegro:
        if el.tag in ("link", "joint", "material"):
            robot.append(copy.deepcopy(el))
    pc = ET.SubElement(robot, "link", {"name": "palm_center"})
    inertial = ET.SubElement(pc, "inertial")
    ET.SubElement(inertial, "mass", {"value": "0"})
    ET.SubElement(inertial, "inertia", {k: "0" for k in ("ixx", "ixy", "ixz", "iyy", "iyz", "izz")})
    pj = ET.SubElement(robot, "joint", {"name": "palm_center_joint", "type": "fixed"})
    ET.SubElement(pj, "parent", {"link": "palm_link"})
    ET.SubElement(pj, "child", {"link": "palm_center"})
    ET.SubElement(pj, "origin", {"xyz": _fmt(PALM_CENTER_XYZ), "rpy": "0 0 0"})
    # Physically invalid inertias (principal moments violating the triangle inequality) are repaired.
    repaired = [n for n in (_repair_link_inertia(link) for link in robot.findall("link")) if n]
    if repaired:
        robot.insert(1, ET.Comment(f" Inertias repaired (triangle inequality, robots/generate.py): {', '.join(repaired)} "))
    # Replace every collision element by the fitted spheres.
    for link in robot.findall("link"):
        for col in link.findall("collision"):
            link.remove(col)
        for i, (c, r) in enumerate(spheres.get(link.get("name"), [])):
            col = ET.SubElement(link, "collision", {"name": f"{link.get('name')}_sphere{i}"})
            ET.SubElement(col, "origin", {"xyz": _fmt(c), "rpy": "0 0 0"})
            geo = ET.SubElement(col, "geometry")
            ET.SubElement(geo, "sphere", {"radius": f"{r:.9g}"})
    tree = ET.ElementTree(robot)
    ET.indent(tree, space="  ")
    return tree


def urdf_text(spheres: dict[str, list[tuple[list[float], float]]]) -> str:
    """The URDF file's exact text for a sphere model (what main() writes)."""
    root = compose_urdf(spheres).getroot()
    return '<?xml version="1.0" encoding="utf-8"?>\n' + ET.tostring(root, encoding="unicode") + "\n"


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--out", type=Path, default=assets.ROBOT_DIR)
    args = parser.parse_args()
    args.out.mkdir(parents=True, exist_ok=True)
    spheres: dict[str, list[tuple[list[float], float]]] = {}
    report = []
    links = {
        el.get("name"): el
        for src in (PANDA_URDF, ALLEGRO_URDF)
        for el in ET.parse(assets.erd_robot_file(src)).getroot().findall("link")
    }
    for name, k in NUM_SPHERES.items():
        uri, origin = link_mesh(links[name])
        mesh = trimesh.load(assets.resolve_uri(uri), force="mesh")
        mesh.apply_transform(origin)
        centers, radii = fit_spheres(mesh, k)
        q = fit_quality(mesh, centers, radii)
        spheres[name] = [([round(float(x), 6) for x in c], round(float(r), 6)) for c, r in zip(centers, radii)]
        report.append({"link": name, "mesh": uri, "num_spheres": k, **q})
        print(
            f"{name:16s} n={k:2d} gap={q['gap_m'] * 1e3:6.2f} mm "
            f"bulge={q['bulge_m'] * 1e3:6.2f} mm (hull {q['bulge_hull_m'] * 1e3:5.2f}) hausdorff={q['hausdorff_m'] * 1e3:6.2f} mm",
            flush=True,
        )
    (args.out / "franka_allegro.urdf").write_text(urdf_text(spheres))
    data = {
        "source": "robots/generate.py",
        "spheres": [{"link": link, "center_m": c, "radius_m": r} for link, lst in spheres.items() for c, r in lst],
        "fit_report": report,
    }
    (args.out / "collision_spheres.json").write_text(json.dumps(data, indent=1) + "\n")
    lines = [
        "# Collision spheres: fit report",
        "",
        "Generated by `python robots/generate.py`. Distances between the link mesh surface and the surface of",
        "the union of its spheres, in mm: *gap* = worst mesh point outside all spheres (uncovered), *bulge* =",
        "worst sphere-union point outside the mesh, *hull bulge* = the same outside the mesh's convex hull",
        "(the difference is concavities the spheres fill: joint clearance slots, the palm's back cavity),",
        "*Hausdorff* = symmetric worst case of the two surfaces (sampled: ~0.5 mm resolution).",
        "",
        "| link | spheres | gap [mm] | bulge [mm] | hull bulge [mm] | Hausdorff [mm] | mesh |",
        "|---|---:|---:|---:|---:|---:|---|",
    ]
    for r in report:
        lines.append(
            f"| {r['link']} | {r['num_spheres']} | {r['gap_m'] * 1e3:.1f} | {r['bulge_m'] * 1e3:.1f} | "
            f"{r['bulge_hull_m'] * 1e3:.1f} | "
            f"{r['hausdorff_m'] * 1e3:.1f} | `{r['mesh'].split('robots/')[-1]}` |"
        )
    lines.append(f"| **total** | {sum(r['num_spheres'] for r in report)} | | | | | |")
    (args.out / "SPHERES.md").write_text("\n".join(lines) + "\n")
    print(f"wrote {args.out}/franka_allegro.urdf, collision_spheres.json, SPHERES.md")


if __name__ == "__main__":
    main()
