"""The generated head: closed, metric, in {H}, landmarks on the surface, cached (real MediaPipe)."""

from __future__ import annotations

import numpy as np
import open3d as o3d
import pytest

from facewash.sim.head import HeadError, generate_head


@pytest.fixture(scope="module")
def cache(tmp_path_factory):
    return tmp_path_factory.mktemp("head_cache")


@pytest.fixture(scope="module")
def head(cache):
    return generate_head(cache_dir=cache)


def _o3d(head):
    return o3d.geometry.TriangleMesh(
        o3d.utility.Vector3dVector(head.vertices), o3d.utility.Vector3iVector(head.faces)
    )


def test_head_is_closed_outward_and_head_sized(head):
    m = _o3d(head)
    assert m.is_watertight() and m.is_orientable() and not m.is_self_intersecting()
    # Signed volume (divergence theorem) is positive iff the triangles face outwards.
    tri = head.vertices[head.faces]
    vol = np.einsum("ij,ij->i", tri[:, 0], np.cross(tri[:, 1], tri[:, 2])).sum() / 6.0
    print(f"head volume {vol * 1e3:.2f} L, bbox {np.ptp(head.vertices, axis=0).round(3)} m")
    assert 3.0e-3 < vol < 6.0e-3
    size = np.ptp(head.vertices, axis=0)
    assert 0.13 < size[0] < 0.17  # breadth
    assert 0.17 < size[2] < 0.23  # glabella to back of the head: side views see a head
    assert head.vertices[:, 2].min() < -0.10


def test_landmarks_are_surface_vertices_in_the_head_frame(head):
    L = head.landmarks_H
    assert L.shape == (468, 3)
    np.testing.assert_array_equal(L, head.vertices[:468])
    assert np.linalg.norm(L[234] - L[454]) == pytest.approx(0.14, abs=1e-9)
    assert L[263, 0] > 0.02 and L[33, 0] < -0.02  # x to the person's left
    assert L[10, 1] > L[1, 1] > L[152, 1]  # y up: forehead, nose, chin
    assert np.argmax(L[:, 2]) in (1, 4, 5, 19, 94, 195)  # z out of the face: the nose
    assert 0.06 < L[1, 2] < 0.09
    # Normals point outwards at the nose tip.
    assert head.normals[1, 2] > 0.8


def test_texture_coordinates_and_files(head):
    assert head.uv.shape == (len(head.faces), 3, 2)
    assert np.all((head.uv >= 0) & (head.uv <= 1))
    assert head.texture.dtype == np.uint8 and head.texture.ndim == 3
    text = head.obj_path.read_text()
    assert text.startswith("mtllib head.mtl")
    assert sum(line.startswith("v ") for line in text.splitlines()) == len(head.vertices)
    assert "map_Kd head.png" in head.mtl_path.read_text()
    assert head.png_path.is_file()
    # The face triangles use the photo: their texture varies; the skull uses flat patches.
    face_uv = head.uv[head.face_mask].reshape(-1, 2)
    assert np.ptp(face_uv, axis=0).min() > 0.3


def test_cache_returns_the_same_head(head, cache):
    again = generate_head(cache_dir=cache)
    assert again.obj_path == head.obj_path
    np.testing.assert_array_equal(again.vertices, head.vertices)


def test_deformation_is_smooth_seeded_and_keeps_landmarks_on_the_surface(head, cache):
    a = generate_head(deform=1.0, seed=1, cache_dir=cache)
    b = generate_head(deform=1.0, seed=2, cache_dir=cache)
    assert a.obj_path != b.obj_path != head.obj_path
    np.testing.assert_array_equal(a.landmarks_H, a.vertices[:468])
    d = np.linalg.norm(a.vertices - head.vertices, axis=1)
    print(f"deform=1: displacement mean {d.mean() * 1e3:.2f} mm, max {d.max() * 1e3:.2f} mm")
    assert 0.5e-3 < d.mean() < 8e-3 and d.max() < 0.02
    assert not np.allclose(a.vertices, b.vertices)
    assert _o3d(a).is_watertight()


def test_photo_without_a_face_is_refused(cache):
    with pytest.raises(HeadError, match="found 0 faces"):
        generate_head(np.full((256, 256, 3), 127, np.uint8), cache_dir=cache)
    with pytest.raises(HeadError, match="scale"):
        generate_head(scale=1.0, cache_dir=cache)
