"""Every sample of a plan against a skin: force, deepest point, touching, keep-out distance of
the touching patch, and the brushed-patch coverage of each region.

A sample *touches* when any bristle (rim included) meets the skin. Per region:

* per sample: the normal force (N), the deepest point of the brush face inside the skin (m),
  whether it touches, and the distance (m) from the touching bristles' skin points to the
  nearest keep-out loop (``regions.json`` ``keepout``; 3D, 0 inside a loop; ``inf`` where
  nothing touches);
* the brushed-patch coverage: the share of the region's cleanable points (outside the keep-out
  margin, as the planner counts them: :func:`facewash.planning.waypoints.cleanable_mask`),
  projected onto the skin, that some sample's brush reaches: within the brush radius of its
  axis, no more than ``reach`` (m, 0.5 mm) in front of the undeformed face and not behind the
  first skin surface along the bristle line (a straight bristle cannot reach round a ridge).

:func:`evaluate_region` works on arrays; :func:`evaluate_plan_dir` reads a plan directory
(``trajectories/NAME.csv`` joints -> forward kinematics -> X_BT with the plan's tool).
Units: m, N; {B}.
"""

from __future__ import annotations

import json
from dataclasses import dataclass, field, fields
from pathlib import Path
from typing import Any

import numpy as np
from scipy.spatial import cKDTree

from facewash.contact.brush import DEFAULT_PITCH, BrushContact, bristle_grid, brush_contact
from facewash.contact.skin import SkinMesh
from facewash.planning.waypoints import cleanable_mask
from facewash.robot.tool import ToolConfig

__all__ = [
    "RegionContact",
    "evaluate_region",
    "patch_coverage",
    "patch_keepout_distance",
    "loop_distance",
    "plan_tool",
    "evaluate_plan_dir",
    "summary_rows",
]


@dataclass
class RegionContact:
    """The brush model along one region's trajectory (arrays per sample) and its summary.

    ``force`` (N,) N; ``deepest`` (N,) m; ``touching`` (N,) bool; ``keepout_distance`` (N,) m;
    ``over_limit`` (N,) bool (some bristle beyond the deflection limit); ``patch_coverage``
    share of the cleanable points brushed; ``cleanable`` how many there are;
    ``metrics`` the summary (see :meth:`summary`)."""

    name: str
    force: np.ndarray
    deepest: np.ndarray
    touching: np.ndarray
    keepout_distance: np.ndarray
    over_limit: np.ndarray
    patch_coverage: float
    cleanable: int
    metrics: dict[str, Any] = field(default_factory=dict)


def _segment_distance(p: np.ndarray, a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """(N,) m: distance from points p (N,3) to the nearest of the segments a -> b (M,3)."""
    ab = b - a
    t = np.einsum("nmj,mj->nm", p[:, None, :] - a[None], ab) / np.maximum(
        np.einsum("ij,ij->i", ab, ab), 1e-18
    )
    q = a[None] + np.clip(t, 0.0, 1.0)[..., None] * ab[None]
    return np.sqrt(np.min(np.sum((p[:, None, :] - q) ** 2, axis=2), axis=1))


def _inside_loop(p: np.ndarray, loop: np.ndarray, band: float) -> np.ndarray:
    """(N,) bool: points within ``band`` (m) of the loop's best-fit plane whose projection
    falls inside the loop (even-odd rule in the plane)."""
    c = loop.mean(axis=0)
    _, _, Vt = np.linalg.svd(loop - c)
    u, v, n = Vt
    q = p - c
    near = np.abs(q @ n) <= band
    x, y = q @ u, q @ v
    lx, ly = (loop - c) @ u, (loop - c) @ v
    x0, y0, x1, y1 = lx, ly, np.roll(lx, -1), np.roll(ly, -1)
    crosses = (y0[None] > y[:, None]) != (y1[None] > y[:, None])
    with np.errstate(divide="ignore", invalid="ignore"):
        xs = x0[None] + (y[:, None] - y0[None]) * (x1 - x0)[None] / (y1 - y0)[None]
    inside = np.sum(crosses & (x[:, None] < xs), axis=1) % 2 == 1
    return near & inside


def loop_distance(
    p_B: np.ndarray, loops_B: list[np.ndarray], band: float = 0.005, chunk: int = 20000
) -> np.ndarray:
    """(N,) m: distance from skin points (N,3) to the nearest keep-out loop: the 3D distance
    to its edges, 0 for a point over its inside (within ``band`` m of the loop's best-fit
    plane, projection inside the loop). Unlike
    :func:`facewash.planning.waypoints.keepout_distance` (0 within 25 mm of the plane, meant
    for brush centres) a skin point of the chin 23 mm from the mouth's loop is not "inside"
    the mouth. Each loop is measured exactly for the points within 20 mm of its bounding
    ball; farther points get the lower bound (distance to the ball): the answer is exact
    below 20 mm."""
    p = np.atleast_2d(np.asarray(p_B, dtype=float))
    out = np.full(len(p), np.inf)
    for loop in loops_B:
        L = np.asarray(loop, dtype=float)
        if len(L) < 2:
            continue
        c = L.mean(axis=0)
        rad = float(np.max(np.linalg.norm(L - c, axis=1)))
        dc = np.linalg.norm(p - c, axis=1)
        d_loop = np.clip(dc - rad, 0.0, None)  # a lower bound everywhere
        near = np.flatnonzero(d_loop < 0.02)
        for a in range(0, len(near), chunk):
            i = near[a : a + chunk]
            d = _segment_distance(p[i], L, np.roll(L, -1, axis=0))
            if len(L) >= 3:
                d[_inside_loop(p[i], L, band)] = 0.0
            d_loop[i] = d
        out = np.minimum(out, d_loop)
    return out


def patch_keepout_distance(bc: BrushContact, keepouts_B: list[np.ndarray]) -> np.ndarray:
    """(N,) m: per sample, the distance from its touching bristles' skin points to the
    nearest keep-out loop (:func:`loop_distance`), over every touching point; ``inf`` where
    nothing touches."""
    n = len(bc.X_BT)
    out = np.full(n, np.inf)
    if not keepouts_B:
        return out
    p, rows = bc.patch_points_B()
    if len(p):
        np.minimum.at(out, rows, loop_distance(p, keepouts_B))
    return out


def patch_coverage(
    bc: BrushContact,
    points_B: np.ndarray,
    reach: float = 0.0005,
    chunk: int = 400,
) -> np.ndarray:
    """(P,) bool: the skin points ``points_B`` (m, {B}, on the skin) that some sample's brush
    reaches (within the radius, at most ``reach`` in front of the face, and not behind the
    first skin surface along the nearest bristle line by more than ``reach`` + the pitch)."""
    P = np.asarray(points_B, dtype=float)
    hit = np.zeros(len(P), bool)
    if len(P) == 0:
        return hit
    g = bc.grid
    R = g.radius
    slack = reach + 2.0 * np.sqrt(np.max(g.area)) if np.any(g.area > 0) else reach
    lo = np.min(bc.gap, axis=1)
    cand = np.flatnonzero(lo <= reach)
    tree, gtree = cKDTree(P), cKDTree(g.xy)
    # a reachable point lies in the cylinder r <= R, lo - slack <= z <= reach about the TCP
    ball = np.hypot(R, np.maximum(np.clip(-lo, 0.0, bc.behind) + slack, reach)) + 1e-6
    for a in range(0, len(cand), chunk):
        idx = cand[a : a + chunk]
        X = bc.X_BT[idx]
        lists = tree.query_ball_point(X[:, :3, 3], ball[idx])
        cnt = np.array([len(x) for x in lists])
        if cnt.sum() == 0:
            continue
        s = np.repeat(np.arange(len(idx)), cnt)
        j = np.concatenate([np.asarray(x, dtype=np.int64) for x in lists])
        keep = ~hit[j]  # a point already brushed need not be tested again
        s, j = s[keep], j[keep]
        v = P[j] - X[s, :3, 3]
        q = np.einsum("nji,nj->ni", X[s, :3, :3], v)  # into {T}
        ok = (np.hypot(q[:, 0], q[:, 1]) <= R) & (q[:, 2] <= reach)
        if not np.any(ok):
            continue
        _, b = gtree.query(q[ok, :2])
        first = bc.gap[idx[s[ok]], b]
        ok2 = q[ok, 2] <= first + slack
        hit[j[ok][ok2]] = True
    return hit


def evaluate_region(
    name: str,
    X_BT: np.ndarray,
    skin: SkinMesh,
    tool: ToolConfig,
    region_points_B: np.ndarray,
    cleanable: np.ndarray,
    keepouts_B: list[np.ndarray],
    keepout_margin: float,
    pitch: float = DEFAULT_PITCH,
    reach: float = 0.0005,
) -> RegionContact:
    """The brush model on every sample ``X_BT`` (N,4,4) of region ``name`` against ``skin``.

    ``region_points_B`` (P,3) the region's points (projected onto ``skin`` here) and
    ``cleanable`` (P,) bool the ones the coverage counts; ``keepouts_B`` the keep-out polygons
    and ``keepout_margin`` (m) the distance a touching bristle must keep from them."""
    bc = brush_contact(X_BT, skin, tool, grid=bristle_grid(tool.brush_radius, pitch))
    touching = bc.in_contact
    kd = patch_keepout_distance(bc, keepouts_B)
    pts = np.asarray(region_points_B, dtype=float)[np.asarray(cleanable, dtype=bool)]
    on_skin = skin.closest_points(pts) if len(pts) else pts
    cov = float(np.mean(patch_coverage(bc, on_skin, reach))) if len(pts) else 1.0
    rc = RegionContact(
        name, bc.force, bc.max_compression, touching, kd, bc.over_limit, cov, int(len(pts))
    )
    rc.metrics = _summary(rc, tool, keepout_margin)
    return rc


def _summary(rc: RegionContact, tool: ToolConfig, margin: float) -> dict[str, Any]:
    t = rc.touching
    m: dict[str, Any] = {"samples": int(len(t)), "touching_samples": int(t.sum())}
    m["patch_coverage"] = rc.patch_coverage
    m["cleanable_points"] = rc.cleanable
    if not np.any(t):
        return m
    f, d = rc.force[t], rc.deepest[t]
    m.update(
        force_mean=float(f.mean()),
        force_p95=float(np.percentile(f, 95)),
        force_max=float(f.max()),
        force_over_max=int(np.sum(f > tool.force_max)),
        force_in_band=float(np.mean((f >= tool.force_min) & (f <= tool.force_max))),
        deepest_max=float(d.max()),
        deepest_p95=float(np.percentile(d, 95)),
        deeper_than_limit=float(np.mean(d > tool.bristle_max_deflection)),
        deeper_than_5mm=float(np.mean(d > 0.005)),
        keepout_min=float(rc.keepout_distance[t].min()),
        keepout_violations=int(np.sum(rc.keepout_distance[t] < margin)),
    )
    return m


def _param(d: Any, key: str) -> Any:
    """``key`` anywhere in a nested dict (plan.json parameters may be nested in sections)."""
    if isinstance(d, dict):
        if key in d:
            return d[key]
        for v in d.values():
            r = _param(v, key)
            if r is not None:
                return r
    return None


def plan_tool(meta: dict[str, Any], where: str = "plan.json") -> tuple[ToolConfig, np.ndarray]:
    """The brush (a :class:`ToolConfig`) and ``X_ET`` (4x4) of a plan.json document: the
    geometry from ``tool``, the bristle fields from ``parameters.tool`` when the plan
    recorded them, defaults otherwise."""
    tool = meta.get("tool")
    if not isinstance(tool, dict) or "T_flange_tool" not in tool:
        raise ValueError(f"{where}: field tool.T_flange_tool missing")
    X_ET = np.asarray(tool["T_flange_tool"], dtype=float)
    if X_ET.shape != (4, 4):
        raise ValueError(f"{where}: tool.T_flange_tool is not 4x4")
    names = {f.name for f in fields(ToolConfig)}
    kw = {}
    for src in (_param(meta.get("parameters", {}), "tool") or {}, tool):
        kw.update({k: float(v) for k, v in src.items() if k in names and v is not None})
    return ToolConfig(**kw), X_ET


def evaluate_plan_dir(
    plan_dir: str | Path,
    skin: SkinMesh,
    regions: list[str] | None = None,
    pitch: float = DEFAULT_PITCH,
) -> dict[str, RegionContact]:
    """:func:`evaluate_region` on every trajectory of a plan directory (or ``regions``)."""
    from facewash.io.plan_io import read_trajectory_csv
    from facewash.io.recon_io import read_cloud
    from facewash.io.regions_io import read_regions
    from facewash.robot.kinematics import fk_flange_batch

    root = Path(plan_dir)
    meta = json.loads((root / "plan.json").read_text())
    tool, X_ET = plan_tool(meta, str(root / "plan.json"))
    margin = float(_param(meta.get("parameters", {}), "keepout_margin") or 0.008)
    doc, clouds = read_regions(root)
    keepouts = [np.asarray(v["points"], dtype=float) for v in doc.get("keepout", {}).values()]
    cloud, _, _ = read_cloud(root / "face.ply")
    out = {}
    for csv in sorted((root / "trajectories").glob("*.csv")):
        name = csv.stem
        if regions is not None and name not in regions:
            continue
        if name not in clouds:
            raise ValueError(f"{csv}: no cleaning region '{name}' in {root / 'regions.json'}")
        _, _, Q = read_trajectory_csv(csv)
        X = fk_flange_batch(Q) @ X_ET
        pts = clouds[name][0]
        clean = cleanable_mask(pts, keepouts, cloud, tool.brush_radius, margin)
        out[name] = evaluate_region(name, X, skin, tool, pts, clean, keepouts, margin, pitch)
    return out


def summary_rows(res: dict[str, RegionContact]) -> list[list[str]]:
    """One table row per region: touching samples, force mean / p95 / max (N), deepest max /
    p95 (mm), share deeper than 5 mm, keep-out distance min (mm) and violations, coverage."""
    rows = []
    for name, rc in res.items():
        m = rc.metrics

        def g(k: str, s: float = 1.0, f: str = "{:.2f}", m: dict = m) -> str:
            return f.format(m[k] * s) if k in m else "-"

        rows.append(
            [
                name,
                f"{m['touching_samples']}/{m['samples']}",
                g("force_mean"),
                g("force_p95"),
                g("force_max"),
                g("deepest_p95", 1e3, "{:.1f}"),
                g("deepest_max", 1e3, "{:.1f}"),
                g("deeper_than_5mm", 100, "{:.0f}%"),
                g("keepout_min", 1e3, "{:.1f}"),
                str(m.get("keepout_violations", "-")),
                f"{100 * rc.patch_coverage:.1f}%",
            ]
        )
    return rows
