"""The report's tables, built from the public documents (``regions.json``, ``plan.json``) and
the perception accuracy numbers: our values beside the method's published ones.

Display units: curvature |H| 1/m, |K| 1/m^2, surface variation dimensionless; lengths mm,
angles deg, times s. Each function returns a :class:`facewash.viz.report.Table`.
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from typing import Any

import numpy as np

from facewash.viz.report import Table

__all__ = [
    "FEATURES",
    "method_table",
    "anatomical_table",
    "threshold_table",
    "cleaning_table",
    "plan_metrics_table",
    "method_comparison_table",
    "perception_table",
    "summary_table",
]

FEATURES = ("surface_variation", "mean_curvature", "gaussian_curvature")
_FEATURE_LABEL = {
    "surface_variation": "SV",
    "mean_curvature": "|H| 1/m",
    "gaussian_curvature": "|K| 1/m²",
}


def _f(v: Any) -> float | None:
    if v is None:
        return None
    try:
        x = float(v)
    except (TypeError, ValueError):
        return None
    return x if math.isfinite(x) else None


def _abs(v: Any) -> float | None:
    x = _f(v)
    return None if x is None else abs(x)


def method_table(regions_doc: Mapping[str, Any]) -> dict[str, dict[str, float | None]]:
    """The method's per-region features (region base name -> feature -> value or None), from
    ``regions.json`` (``method_table``) or else from :mod:`facewash.regions.merge`."""
    t = regions_doc.get("method_table")
    if isinstance(t, dict) and t:
        return {k: {f: _f(v.get(f)) for f in FEATURES} for k, v in t.items()}
    from facewash.regions.merge import METHOD_TABLE

    return {k: dict(zip(FEATURES, v, strict=True)) for k, v in METHOD_TABLE.items()}


def _method_thresholds(regions_doc: Mapping[str, Any]) -> dict[str, float | None]:
    th = regions_doc.get("thresholds", {})
    m = th.get("method") if isinstance(th, dict) else None
    if isinstance(m, dict):
        return {f: _f(m.get(f)) for f in FEATURES}
    from facewash.regions.merge import METHOD_THRESHOLDS

    return {f: METHOD_THRESHOLDS.get(f) for f in FEATURES}


def _key(r: Mapping[str, Any]) -> str:
    return str(r.get("key") or (f"{r['side']}_{r['name']}" if r.get("side") else r["name"]))


def anatomical_table(regions_doc: Mapping[str, Any]) -> Table:
    """Table 1: features of the 16 anatomical regions, ours beside the method's (the method
    reports one value per region name; left and right share it). Cells over our thresholds are
    marked."""
    paper = method_table(regions_doc)
    th = {f: _f(regions_doc.get("thresholds", {}).get(f)) for f in FEATURES}
    header = ["region", "points"]
    for f in FEATURES:
        header += [f"{_FEATURE_LABEL[f]} ours", f"{_FEATURE_LABEL[f]} paper"]
    header.append("complex")
    rows, marks = [], []
    for r in regions_doc.get("anatomical", []):
        p = paper.get(r["name"], {})
        row: list[object] = [_key(r).replace("_", " "), r.get("points")]
        for f in FEATURES:
            ours = _abs(r.get(f))
            if ours is not None and th[f] is not None and ours > th[f]:
                marks.append((len(rows), len(row)))
            row += [ours, p.get(f)]
        row.append(bool(r.get("complex")))
        if r.get("complex"):
            marks.append((len(rows), len(row) - 1))
        rows.append(row)
    return Table(header, rows, "Table 1: anatomical regions, curvature features", marks)


def threshold_table(regions_doc: Mapping[str, Any]) -> Table:
    """Table 2: complexity thresholds (mean + 1 std over the anatomical regions), ours beside
    the method's, and the region complexity before and after the merge."""
    th = regions_doc.get("thresholds", {})
    m = _method_thresholds(regions_doc)
    rows: list[list[object]] = [[_FEATURE_LABEL[f], _f(th.get(f)), m[f]] for f in FEATURES]
    c = regions_doc.get("complexity", {})
    rows.append(["complexity, 16 anatomical", _f(c.get("anatomical")), None])
    rows.append(["complexity, 9 cleaning", _f(c.get("cleaning")), None])
    cap = "Table 2: thresholds (" + str(th.get("rule", "mean + 1 std")) + ") and complexity"
    return Table(["feature", "ours", "paper"], rows, cap)


def cleaning_table(regions_doc: Mapping[str, Any]) -> Table:
    """Table 3: the 9 cleaning regions, their anatomical members and features."""
    header = ["cleaning region", "members", "points"] + [_FEATURE_LABEL[f] for f in FEATURES]
    rows = []
    for r in regions_doc.get("cleaning", []):
        members = ", ".join(str(m).replace("_", " ") for m in r.get("members", []))
        rows.append(
            [_key(r).replace("_", " "), members, r.get("points")]
            + [_abs(r.get(f)) for f in FEATURES]
        )
    return Table(header, rows, "Table 3: cleaning regions (merged anatomical regions)")


_METRICS: tuple[tuple[str, str, float], ...] = (
    ("samples", "samples", 1.0),
    ("duration", "duration s", 1.0),
    ("max_translation_step", "max step mm", 1e3),
    ("max_rotation_step", "max rot deg", 180 / np.pi),
    ("max_joint_step", "max joint deg", 180 / np.pi),
    ("configuration_flips", "config flips", 1.0),
    ("ik_failures", "IK failures", 1.0),
    ("min_clearance", "min clearance mm", 1e3),
    ("normal_alignment_error_mean", "align err mean deg", 180 / np.pi),
    ("normal_alignment_error_max", "align err max deg", 180 / np.pi),
    ("coverage", "coverage %", 100.0),
)


def _metrics_of(entry: Mapping[str, Any]) -> Mapping[str, Any]:
    m = entry.get("metrics")
    return m if isinstance(m, dict) else entry


def plan_metrics_table(region_meta: Mapping[str, Mapping[str, Any]], method: str) -> Table:
    """Per-region plan metrics of one plan (``plan.json`` regions), with failed regions
    marked in the ``valid`` column."""
    header = ["region"] + [label for _, label, _ in _METRICS] + ["valid"]
    rows, marks = [], []
    for name, entry in region_meta.items():
        m = _metrics_of(entry)
        row: list[object] = [name.replace("_", " ")]
        for key, _, scale in _METRICS:
            v = _f(m.get(key))
            if v is not None and key in ("samples", "configuration_flips", "ik_failures"):
                row.append(int(v))
            else:
                row.append(None if v is None else v * scale)
        valid = entry.get("valid")
        row.append(bool(valid) if valid is not None else None)
        if valid is False:
            marks.append((len(rows), len(row) - 1))
        rows.append(row)
    return Table(header, rows, f"Plan metrics, method '{method}'", marks)


def method_comparison_table(
    metas: Mapping[str, Mapping[str, Mapping[str, Any]]],
    keys: tuple[str, ...] = ("coverage", "duration", "max_joint_step", "min_clearance"),
) -> Table:
    """One row per region, for each method the chosen metrics side by side plus validity."""
    methods = list(metas)
    labels = {k: (lbl, s) for k, lbl, s in _METRICS}
    header = ["region"]
    for k in keys:
        header += [f"{labels[k][0]} {m}" for m in methods]
    header += [f"valid {m}" for m in methods]
    names: list[str] = []
    for m in methods:
        names += [n for n in metas[m] if n not in names]
    rows, marks = [], []
    for n in names:
        row: list[object] = [n.replace("_", " ")]
        for k in keys:
            for m in methods:
                v = _f(_metrics_of(metas[m].get(n, {})).get(k))
                row.append(None if v is None else v * labels[k][1])
        for m in methods:
            v = metas[m].get(n, {}).get("valid")
            if v is False:
                marks.append((len(rows), len(row)))
            row.append(None if v is None else bool(v))
        rows.append(row)
    return Table(header, rows, "Ours beside the method's planner ('paper')", marks)


def perception_table(stats: Mapping[str, Mapping[str, float]]) -> Table:
    """Accuracy vs ground truth: rows of error statistics (m, shown in mm) such as
    ``{"landmarks": {"n": 430, "median": 0.0012, ...}, "cloud to true surface": {...}}``."""
    cols = ("n", "median", "mean", "p95", "max")
    rows = []
    for name, s in stats.items():
        row: list[object] = [name]
        for c in cols:
            v = _f(s.get(c))
            row.append(int(v) if (c == "n" and v is not None) else None if v is None else v * 1e3)
        rows.append(row)
    header = ["quantity", "count", "median mm", "mean mm", "p95 mm", "max mm"]
    return Table(header, rows, "Perception accuracy against the simulator's ground truth")


def summary_table(result: Any) -> str:
    """A plain-text table of the per-region figures of a ``PlanResult`` (``facewash plan``):
    validity, samples, duration (s), coverage, clearance (mm), flips, IK failures, normal
    alignment (deg), planning time (s); then the failures of every invalid region."""
    cols = (
        ("region", 18),
        ("valid", 5),
        ("samples", 7),
        ("dur s", 6),
        ("cover", 6),
        ("clear mm", 8),
        ("flips", 5),
        ("IK fail", 7),
        ("align deg", 9),
        ("time s", 6),
    )
    lines = [" ".join(f"{c:>{w}}" for c, w in cols)]
    for k, rp in result.regions.items():
        m = rp.metrics
        vals = (
            k,
            "yes" if rp.valid else "NO",
            rp.samples,
            f"{m.get('duration', 0):.1f}",
            f"{m.get('coverage', 0) * 100:.1f}%",
            f"{m.get('min_clearance', float('nan')) * 1e3:.1f}",
            m.get("configuration_flips", "-"),
            m.get("ik_failures", "-"),
            f"{np.degrees(m.get('normal_alignment_error_mean', float('nan'))):.1f}",
            f"{rp.planning_time:.1f}",
        )
        lines.append(" ".join(f"{str(v):>{w}}" for v, (_, w) in zip(vals, cols, strict=True)))
    lines.append(f"plan valid: {'yes' if result.valid else 'NO'}")
    for k, rp in result.regions.items():
        if rp.failures:
            lines.append(f"  {k}: " + "; ".join(rp.failures))
    return "\n".join(lines)
