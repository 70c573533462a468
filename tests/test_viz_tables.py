"""Report tables from regions.json / plan.json documents: our values beside the method's,
marks where a value exceeds our threshold or a region failed, units converted for display."""

from __future__ import annotations

import numpy as np

from facewash.regions.merge import METHOD_TABLE, METHOD_THRESHOLDS
from facewash.viz.tables import (
    anatomical_table,
    cleaning_table,
    method_comparison_table,
    perception_table,
    plan_metrics_table,
    threshold_table,
)

DOC = {
    "anatomical": [
        {"name": "forehead", "side": None, "key": "forehead", "points": 100,
         "surface_variation": 0.01, "mean_curvature": -12.0, "gaussian_curvature": 150.0,
         "complex": False},
        {"name": "orbital", "side": "left", "points": 50,
         "surface_variation": 0.05, "mean_curvature": 20.0, "gaussian_curvature": -500.0,
         "complex": True},
    ],
    "cleaning": [
        {"name": "orbital", "side": "left", "members": ["left_orbital"], "points": 50,
         "surface_variation": 0.05, "mean_curvature": 20.0, "gaussian_curvature": -500.0},
    ],
    "thresholds": {"surface_variation": 0.03, "mean_curvature": 15.0,
                   "gaussian_curvature": 400.0, "rule": "mean + 1 std"},
    "complexity": {"anatomical": 12.5, "cleaning": 7.0},
}  # fmt: skip


def test_anatomical_table_ours_beside_paper_with_marks() -> None:
    t = anatomical_table(DOC)
    assert t.header[2:4] == ["SV ours", "SV paper"]
    fh, orb = t.rows
    # Magnitudes of H and K (the thresholds apply to |H|, |K|); paper values by region name.
    assert fh[0] == "forehead" and fh[4] == 12.0 and fh[3] == METHOD_TABLE["forehead"][0]
    assert orb[0] == "left orbital" and orb[6] == 500.0 and orb[7] == METHOD_TABLE["orbital"][2]
    # Left orbital exceeds all three thresholds and is complex; the forehead nothing.
    assert set(t.marks) == {(1, 2), (1, 4), (1, 6), (1, 8)}


def test_threshold_and_cleaning_tables() -> None:
    t = threshold_table(DOC)
    assert t.rows[0][1:] == [0.03, METHOD_THRESHOLDS["surface_variation"]]
    assert t.rows[-2][1] == 12.5 and t.rows[-1][1] == 7.0
    c = cleaning_table(DOC)
    assert c.rows == [["left orbital", "left orbital", 50, 0.05, 20.0, 500.0]]


def test_plan_tables_units_and_failures() -> None:
    ours = {
        "forehead": {"valid": True, "samples": 10, "duration": 3.0, "max_joint_step": np.pi / 180,
                     "min_clearance": 0.012, "coverage": 0.97},
        "nasal": {"valid": False, "metrics": {"samples": 4, "coverage": 0.5}},
    }  # fmt: skip
    paper = {"forehead": {"valid": False, "coverage": 0.99}}
    t = plan_metrics_table(ours, "ours")
    col = {h: i for i, h in enumerate(t.header)}
    row = t.rows[0]
    assert row[col["max joint deg"]] == 1.0
    assert abs(row[col["min clearance mm"]] - 12.0) < 1e-9
    assert abs(row[col["coverage %"]] - 97.0) < 1e-9
    assert t.rows[1][col["samples"]] == 4 and t.marks == [(1, col["valid"])]
    m = method_comparison_table({"ours": ours, "paper": paper})
    col = {h: i for i, h in enumerate(m.header)}
    assert m.rows[0][col["coverage % paper"]] == 99.0
    assert m.rows[1][col["coverage % paper"]] is None  # paper did not plan the nasal region
    assert set(m.marks) == {(0, col["valid paper"]), (1, col["valid ours"])}


def test_perception_table_in_mm() -> None:
    t = perception_table({"3D landmarks": {"n": 440, "median": 0.0015, "p95": 0.005}})
    assert t.rows == [["3D landmarks", 440, 1.5, None, 5.0, None]]
