"""Brush contact benchmark: the bristle model against Drake's hydroelastic contact, and its speed.

Table 1, the cross-check: a compliant-hydroelastic brush (Drake ``Cylinder`` of the brush
radius R and length 2R, ``AddCompliantHydroelasticProperties`` with E = k R so that its
pressure far from the rim is the bristles' k c) pressed on rigid skins: flat, tilted 20 and 35
deg, a 10 mm-radius bump (the nose tip), a 30 mm-radius bowl (the orbit), and the built-in
head's true mesh at the nose tip, the nasion, the forehead and the cheek (tool z along the
inward vertex normal, or tilted 25 deg). Each row: the bristle model's normal force (along
z_T), Drake's (its force on the brush, component along -z_T), their ratio, and the bristle
model evaluated with Drake's compliant-cylinder pressure law (k min(c, R - r)) against Drake:
when that column agrees and the first does not, the difference is the pressure law at the rim,
not the contact geometry. Then the deepest bristle, the touching share, the times per pose.

Table 2, the speed: every pose of a whole-face sweep (tool z along the inward normal of every
face vertex of the head, 1 mm in; ``--poses`` of them) through the bristle model at three
bristle pitches, against Drake's hydroelastic query on a subset of the same poses (the same-run
baseline), in microseconds per pose.

    .venv/bin/python bench/contact.py
    .venv/bin/python bench/contact.py --poses 20000 --drake-poses 300
"""

from __future__ import annotations

import argparse
import math
import time

import numpy as np

from facewash.contact.brush import bristle_grid, brush_contact
from facewash.contact.hydro import HydroRig, bristle_force_drake_law
from facewash.contact.shapes import bowl_mesh, slab_mesh, sphere_mesh
from facewash.contact.skin import skin_from_mesh
from facewash.robot.tool import ToolConfig

TOOL = ToolConfig()
R = TOOL.brush_radius


def _frame(z: np.ndarray, tilt: float = 0.0) -> np.ndarray:
    """A rotation whose z is ``z`` (unit), then tilted by ``tilt`` about its own x axis."""
    z = z / np.linalg.norm(z)
    a = np.array([1.0, 0.0, 0.0]) if abs(z[0]) < 0.9 else np.array([0.0, 1.0, 0.0])
    x = np.cross(a, z)
    x /= np.linalg.norm(x)
    Rm = np.column_stack([x, np.cross(z, x), z])
    c, s = math.cos(tilt), math.sin(tilt)
    return Rm @ np.array([[1, 0, 0], [0, c, -s], [0, s, c]])


def _place(skin, Rm: np.ndarray, p_surface: np.ndarray, deepest: float | None, uniform=None):
    """Pose with rotation ``Rm`` whose TCP starts 10 mm before ``p_surface`` along -z, moved
    so its deepest bristle is ``deepest`` into the skin (or its centre ``uniform`` in)."""
    X = np.eye(4)
    X[:3, :3] = Rm
    X[:3, 3] = p_surface - 0.010 * Rm[:, 2]
    if uniform is not None:
        X[:3, 3] = p_surface + uniform * Rm[:, 2]
        return X
    d = brush_contact(X, skin, TOOL).offset_for_compression(deepest)[0]
    X[:3, 3] += d * Rm[:, 2]
    return X


def _cases():
    """(name, vertices, faces, closed, pose) of every cross-check case."""
    down = np.array([0.0, 0.0, -1.0])
    V, F = slab_mesh()
    slab = skin_from_mesh(V, F, True, "slab")
    out = [
        ("flat, 2 mm uniform", V, F, True, _place(slab, _frame(down), np.zeros(3), None, 0.002)),
        ("flat, 1 mm uniform", V, F, True, _place(slab, _frame(down), np.zeros(3), None, 0.001)),
    ]
    for deg in (20.0, 35.0):
        X = _place(slab, _frame(down, math.radians(deg)), np.zeros(3), 0.003)
        out.append((f"tilted {deg:.0f} deg, deepest 3 mm", V, F, True, X))
    V, F = sphere_mesh(0.010)
    bump = skin_from_mesh(V, F, True, "bump")
    for d in (0.002, 0.004):
        X = _place(bump, _frame(down), np.array([0, 0, 0.010]), d)
        out.append((f"bump r 10 mm, {d * 1e3:.0f} mm in", V, F, True, X))
    V, F = bowl_mesh(0.030, 0.028)
    bowl = skin_from_mesh(V, F, False, "bowl")
    for d in (0.002, 0.004):
        X = _place(bowl, _frame(down), np.zeros(3), d)
        out.append((f"bowl r 30 mm (orbit), rim {d * 1e3:.0f} mm", V, F, False, X))
    return out


def _head_cases():
    from facewash.sim.head import generate_head

    head = generate_head()
    V, F = head.vertices, head.faces
    skin = skin_from_mesh(V, F, True, "head")
    out = []
    for name, lm, tilt in (
        ("head: nose tip", 1, 0.0),
        ("head: nose tip, tilted 25 deg", 1, 25.0),
        ("head: nasion (concave)", 168, 0.0),
        ("head: forehead", 151, 0.0),
        ("head: cheek", 117, 0.0),
        ("head: cheek, tilted 25 deg", 117, 25.0),
    ):
        p = V[lm]
        X = _place(skin, _frame(-head.normals[lm], math.radians(tilt)), p, 0.003)
        out.append((name + ", deepest 3 mm", V, F, True, X))
    return out, head


def cross_check() -> tuple[list[list[str]], object]:
    head_rows, head = _head_cases()
    rows = []
    for name, V, F, closed, X in _cases() + head_rows:
        skin = skin_from_mesh(V, F, closed, name)
        skin.distance(X[None, :3, 3])  # Open3D builds its BVH on the first query
        t0 = time.perf_counter()
        bc = brush_contact(X, skin, TOOL)
        t_model = time.perf_counter() - t0
        rig = HydroRig(V, F, TOOL)
        rig.force(X)  # first query builds the compliant mesh; time the second
        t0 = time.perf_counter()
        h = rig.force(X)
        t_drake = time.perf_counter() - t0
        f, law = float(bc.force[0]), float(bristle_force_drake_law(bc)[0])
        ratio = h.normal / f if f > 0 else float("nan")
        rows.append(
            [
                name,
                f"{f:.3f}",
                f"{h.normal:.3f}",
                f"{ratio:.2f}",
                "yes" if abs(ratio - 1) <= 0.2 else "no",
                f"{law:.3f}",
                f"{h.normal / law:.3f}" if law > 0 else "-",
                f"{bc.max_compression[0] * 1e3:.2f}",
                f"{100 * bc.touching[0].mean():.0f}",
                f"{t_model * 1e3:.1f}",
                f"{t_drake * 1e3:.1f}",
            ]
        )
    return rows, head


HEAD1 = ["case", "model N", "Drake N", "Drake/model", "within 20%", "model, Drake's law N"]
HEAD1 += ["Drake/that", "deepest mm", "touching %", "model ms", "Drake ms"]


def _print(head: list[str], rows: list[list[str]]) -> None:
    w = [max(len(str(r[i])) for r in [head] + rows) for i in range(len(head))]
    print("  ".join(h.rjust(w[i]) if i else h.ljust(w[i]) for i, h in enumerate(head)))
    for r in rows:
        print("  ".join(str(c).rjust(w[i]) if i else str(c).ljust(w[i]) for i, c in enumerate(r)))


def speed(head, n_poses: int, n_drake: int) -> list[list[str]]:
    V, F = head.vertices, head.faces
    face_v = np.unique(F[head.face_mask])
    rng = np.random.default_rng(0)
    idx = rng.choice(face_v, size=n_poses, replace=len(face_v) < n_poses)
    X = np.stack([np.eye(4)] * n_poses)
    for i, v in enumerate(idx):
        X[i, :3, :3] = _frame(-head.normals[v], rng.uniform(0, math.radians(30)))
        X[i, :3, 3] = V[v] + 0.001 * X[i, :3, 2]
    skin = skin_from_mesh(V, F, True, "head")
    skin.distance(X[:1, :3, 3])  # build the BVH outside the timing
    step = max(1, n_poses // n_drake)
    rows = []
    for pitch in (0.002, 0.0015, 0.001):
        g = bristle_grid(R, pitch)
        t0 = time.perf_counter()
        bc = brush_contact(X, skin, TOOL, grid=g)
        dt = time.perf_counter() - t0
        rows.append(
            [
                f"bristle model, pitch {pitch * 1e3:.1f} mm ({g.size} bristles)",
                str(n_poses),
                f"{dt:.2f}",
                f"{dt / n_poses * 1e6:.0f}",
                f"{np.percentile(bc.force, 95):.2f}",
                f"{np.percentile(bc.force[::step][:n_drake], 95):.2f}",
                f"{np.percentile(bristle_force_drake_law(bc)[::step][:n_drake], 95):.2f}",
            ]
        )
    rig = HydroRig(V, F, TOOL)
    sub = X[::step][:n_drake]
    rig.force(sub[0])
    t0 = time.perf_counter()
    fd = [rig.force(x).normal for x in sub]
    dt = time.perf_counter() - t0
    rows.append(
        [
            "Drake hydroelastic (baseline)",
            str(len(sub)),
            f"{dt:.2f}",
            f"{dt / len(sub) * 1e6:.0f}",
            "-",
            f"{np.percentile(fd, 95):.2f}",
            "-",
        ]
    )
    return rows


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--poses", type=int, default=20000, help="poses of the speed sweep")
    ap.add_argument("--drake-poses", type=int, default=300, help="of them through Drake")
    args = ap.parse_args()
    print(
        f"brush: R {R * 1e3:.0f} mm, bristles {TOOL.brush_length * 1e3:.0f} mm, k "
        f"{TOOL.bristle_stiffness:.3g} N/m^3 (1 N at 2 mm uniform), Drake E = k R = "
        f"{TOOL.bristle_stiffness * R:.3g} Pa"
    )
    rows, head = cross_check()
    print("\n=== bristle model vs Drake hydroelastic (normal force along the brush axis)")
    _print(HEAD1, rows)
    print(
        "(Drake/that: Drake against the bristle model with Drake's pressure law k min(c, R - r): "
        "the cylinder's pressure is its distance to the boundary, which near the rim is the "
        "side wall, so it vanishes at the rim where the bristles push fully)"
    )
    print(f"\n=== speed: whole-face sweep of {args.poses} poses on the built-in head")
    head2 = ["method", "poses", "total s", "us/pose", "force p95 N"]
    head2 += [f"p95 on Drake's {args.drake_poses} N", "same, with Drake's law N"]
    _print(head2, speed(head, args.poses, args.drake_poses))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
