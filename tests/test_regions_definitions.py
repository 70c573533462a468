"""The region loops tile the canonical Face Mesh: every triangle in exactly one region or hole."""

from __future__ import annotations

import numpy as np
from scipy.spatial import cKDTree

from facewash.regions.definitions import (
    ANATOMICAL_NAMES,
    CLEANING_MEMBERS,
    KEEPOUT_LOOPS,
    REGION_LOOPS,
    SIDED_ANATOMICAL,
    UNSIDED_ANATOMICAL,
    split_key,
)
from facewash.regions.topology import load_canonical_face, region_triangles, triangle_labels


def _edges(F):
    return {frozenset((int(f[k]), int(f[(k + 1) % 3]))) for f in F for k in range(3)}


def test_sixteen_regions_five_holes_with_the_method_names():
    assert len(REGION_LOOPS) == 16
    expected = set(UNSIDED_ANATOMICAL) | {
        f"{s}_{n}" for n in SIDED_ANATOMICAL for s in ("left", "right")
    }
    assert set(ANATOMICAL_NAMES) == expected
    assert set(KEEPOUT_LOOPS) == {"left_eye", "right_eye", "mouth", "left_nostril", "right_nostril"}
    assert len(CLEANING_MEMBERS) == 9
    assert split_key("left_orbital") == ("orbital", "left")
    assert split_key("labial_mental") == ("labial_mental", None)


def test_loops_are_closed_polygons_of_mesh_edges():
    _, F = load_canonical_face()
    E = _edges(F)
    for key, loop in {**REGION_LOOPS, **KEEPOUT_LOOPS}.items():
        assert len(set(loop)) == len(loop) >= 3, key
        for i in range(len(loop)):
            assert frozenset((loop[i], loop[(i + 1) % len(loop)])) in E, (key, i)


def test_every_triangle_in_exactly_one_region_or_hole():
    V, F = load_canonical_face()
    labels = triangle_labels(F)
    assert len(labels["_unnamed"]) == 0
    keys = [k for k in labels if k != "_unnamed"]
    assert set(keys) == set(REGION_LOOPS) | set(KEEPOUT_LOOPS)
    counts = np.zeros(len(F), int)
    for k in keys:
        assert len(labels[k]) > 0, k
        counts[labels[k]] += 1
    # the canonical mesh's only boundary is the face oval: all its triangles are inside it
    assert np.all(counts == 1)
    # holes really are the openings: the eye holes lie within their eye-contour loop's vertices
    tris = region_triangles()
    for hole in ("left_eye", "right_eye", "mouth"):
        assert set(tris[hole].ravel()) <= set(KEEPOUT_LOOPS[hole])


def test_tiling_check_can_fail():
    """Without the left temporal loop its triangles are no longer named; a loop that crosses
    another region merges pieces so that some loops bound nothing."""
    _, F = load_canonical_face()
    loops = dict(REGION_LOOPS)
    del loops["left_temporal"]
    labels = triangle_labels(F, region_loops=loops)
    assert "left_temporal" not in labels
    assert len(labels["_unnamed"]) == len(region_triangles()["left_temporal"])
    # a wrong loop: the forehead loop without its glabella part (107-55-193-168-417-285-336)
    bad = dict(REGION_LOOPS)
    fh = list(bad["forehead"])
    i, j = fh.index(107), fh.index(336)
    bad["forehead"] = tuple(fh[: i + 1] + fh[j:])
    labels = triangle_labels(F, region_loops=bad)
    assert "forehead" not in labels or len(labels["_unnamed"]) > 0


def test_sides_are_the_persons_and_left_mirrors_right():
    V, _ = load_canonical_face()
    # MediaPipe landmark 263 = outer corner of the person's left eye: +x on the canonical model
    assert V[263, 0] > 0 > V[33, 0]
    mirror = cKDTree(V).query(V * [-1, 1, 1])[1]
    for key, loop in {**REGION_LOOPS, **KEEPOUT_LOOPS}.items():
        name, side = split_key(key)
        if side is None:
            continue
        xs = V[list(loop), 0]
        assert (xs.mean() > 0) == (side == "left"), key
        other = REGION_LOOPS.get(key.replace(side, "right" if side == "left" else "left"))
        if other is None:
            other = KEEPOUT_LOOPS[key.replace(side, "right" if side == "left" else "left")]
        assert set(mirror[list(loop)]) == set(other), key
