"""The Face Mesh triangulation and the triangles of each region.

The canonical face model (``facewash/data/canonical_face_model.obj``) gives the 468 landmarks'
triangulation (898 triangles, one boundary: the face oval). Cutting it along every loop of
:mod:`facewash.regions.definitions` and flood-filling across the remaining edges yields one
connected set of triangles per region and per keep-out hole. Those triangle sets are what
:mod:`facewash.regions.cut` fills in each view (the union of a region's triangles is its polygon
minus its holes, and stays correct where the projection folds over, e.g. behind the nose).
"""

from __future__ import annotations

from collections import defaultdict
from functools import lru_cache
from pathlib import Path

import numpy as np

from facewash.regions.definitions import KEEPOUT_LOOPS, REGION_LOOPS

__all__ = [
    "TopologyError",
    "load_canonical_face",
    "region_triangles",
    "triangle_labels",
]


class TopologyError(ValueError):
    """The loops do not cut the triangulation into the expected regions."""


@lru_cache(maxsize=1)
def _canonical() -> tuple[np.ndarray, np.ndarray]:
    text = (Path(__file__).resolve().parents[1] / "data" / "canonical_face_model.obj").read_text()
    verts, faces = [], []
    for line in text.splitlines():
        s = line.split()
        if not s:
            continue
        if s[0] == "v":
            verts.append([float(x) for x in s[1:4]])
        elif s[0] == "f":
            faces.append([int(x.split("/")[0]) - 1 for x in s[1:4]])
    V = np.asarray(verts) * 0.01  # cm -> m
    F = np.asarray(faces, dtype=np.int64)
    if V.shape != (468, 3):
        raise TopologyError(f"canonical_face_model.obj: expected 468 vertices, got {len(V)}")
    return V, F


def load_canonical_face() -> tuple[np.ndarray, np.ndarray]:
    """The canonical face model: vertices (468, 3) in metres in the model's frame (x to the
    person's left, y up, z out of the face) and triangles (898, 3) of vertex indices, oriented
    with outward normals. Returns copies."""
    V, F = _canonical()
    return V.copy(), F.copy()


def _loop_edges(loop: tuple[int, ...]) -> set[frozenset[int]]:
    return {frozenset((loop[i], loop[(i + 1) % len(loop)])) for i in range(len(loop))}


def triangle_labels(
    triangles: np.ndarray,
    region_loops: dict[str, tuple[int, ...]] = REGION_LOOPS,
    keepout_loops: dict[str, tuple[int, ...]] = KEEPOUT_LOOPS,
) -> dict[str, np.ndarray]:
    """Cut ``triangles`` (T, 3) along all loops and name each connected piece.

    A piece is named after the loop whose vertex set equals the vertex set of the piece's
    longest boundary loop. Returns key -> triangle indices for every region and hole key, plus
    ``"_unnamed"`` for pieces that match no loop (empty when the loops tile the mesh).
    Raises :class:`TopologyError` if two pieces get the same name.
    """
    tris = np.asarray(triangles, dtype=np.int64)
    all_loops = {**region_loops, **keepout_loops}
    cut: set[frozenset[int]] = set()
    for loop in all_loops.values():
        cut |= _loop_edges(loop)
    edge_tris: dict[frozenset[int], list[int]] = defaultdict(list)
    for i, f in enumerate(tris):
        for k in range(3):
            edge_tris[frozenset((int(f[k]), int(f[(k + 1) % 3])))].append(i)
    label = -np.ones(len(tris), dtype=np.int64)
    n = 0
    for s in range(len(tris)):
        if label[s] >= 0:
            continue
        label[s] = n
        stack = [s]
        while stack:
            i = stack.pop()
            f = tris[i]
            for k in range(3):
                e = frozenset((int(f[k]), int(f[(k + 1) % 3])))
                if e in cut:
                    continue
                for j in edge_tris[e]:
                    if label[j] < 0:
                        label[j] = n
                        stack.append(j)
        n += 1
    by_set = {frozenset(loop): key for key, loop in all_loops.items()}
    out: dict[str, np.ndarray] = {}
    unnamed: list[np.ndarray] = []
    for c in range(n):
        idx = np.flatnonzero(label == c)
        boundary = _longest_boundary(tris[idx])
        key = by_set.get(frozenset(boundary))
        if key is None:
            unnamed.append(idx)
            continue
        if key in out:
            raise TopologyError(f"region loop '{key}' bounds more than one piece of the mesh")
        out[key] = idx
    out["_unnamed"] = np.concatenate(unnamed) if unnamed else np.zeros(0, dtype=np.int64)
    return out


def _longest_boundary(tris: np.ndarray) -> list[int]:
    count: dict[frozenset[int], int] = defaultdict(int)
    directed = []
    for f in tris:
        for k in range(3):
            a, b = int(f[k]), int(f[(k + 1) % 3])
            count[frozenset((a, b))] += 1
            directed.append((a, b))
    nxt: dict[int, list[int]] = defaultdict(list)
    for a, b in directed:
        if count[frozenset((a, b))] == 1:
            nxt[a].append(b)
    loops: list[list[int]] = []
    seen: set[int] = set()
    for s in list(nxt):
        if s in seen:
            continue
        loop = [s]
        seen.add(s)
        u = nxt[s][0]
        while u != s and u not in seen:
            loop.append(u)
            seen.add(u)
            u = nxt[u][0]
        loops.append(loop)
    return max(loops, key=len) if loops else []


@lru_cache(maxsize=1)
def _region_triangles_cached() -> dict[str, np.ndarray]:
    _, F = _canonical()
    labels = triangle_labels(F)
    missing = [k for k in (*REGION_LOOPS, *KEEPOUT_LOOPS) if k not in labels]
    if missing or len(labels["_unnamed"]):
        raise TopologyError(
            f"definitions.py loops do not tile the canonical mesh: missing {missing}, "
            f"{len(labels['_unnamed'])} unnamed triangles"
        )
    return labels


def region_triangles() -> dict[str, np.ndarray]:
    """Key -> (n, 3) landmark-index triangles of each of the 16 regions and 5 keep-out holes,
    from the canonical triangulation cut along the definition loops."""
    _, F = _canonical()
    labels = _region_triangles_cached()
    return {k: F[v] for k, v in labels.items() if k != "_unnamed"}
