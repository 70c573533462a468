"""The brush contact model on skins with closed-form answers (flat, tilted, sphere, bowl), its
depth solve, its patch, and the refusal of bad tool parameters.

The skins are real triangle meshes cast against with Open3D (the same path as the head
meshes); the references are integrals of the compression over the disc done by hand."""

from __future__ import annotations

import math

import numpy as np
import pytest

from facewash.contact.brush import (
    ContactModelError,
    bristle_grid,
    brush_contact,
    offset_for_force,
)
from facewash.contact.shapes import bowl_mesh, slab_mesh, sphere_mesh
from facewash.contact.skin import SkinError, skin_from_cloud, skin_from_mesh
from facewash.robot.tool import ToolConfig, ToolConfigError
from facewash.robot.transforms import make_pose

TOOL = ToolConfig()
K = TOOL.bristle_stiffness
R = TOOL.brush_radius
FINE = 0.0005  # bristle pitch for the analytic comparisons (m)


def _down(tilt: float = 0.0, azimuth: float = 0.0) -> np.ndarray:
    """Rotation of a tool whose z points down (-z_B), tilted by ``tilt`` about the axis at
    ``azimuth`` in the face plane."""
    flip = np.diag([1.0, -1.0, -1.0])
    a = np.array([math.cos(azimuth), math.sin(azimuth), 0.0])
    Kx = np.array([[0, -a[2], a[1]], [a[2], 0, -a[0]], [-a[1], a[0], 0]])
    Rt = np.eye(3) + math.sin(tilt) * Kx + (1 - math.cos(tilt)) * Kx @ Kx
    return flip @ Rt


@pytest.fixture(scope="module")
def slab():
    """Skin z_B <= 0 (a 20 cm x 20 cm x 5 cm box, outward normals)."""
    return skin_from_mesh(*slab_mesh(), closed=True, source="slab")


def _segment_integrals(a: float, b: float, r: float) -> tuple[float, float]:
    """Over the disc of radius r: integral of max(0, a + b u) dA and of u max(0, a + b u) dA
    (u a coordinate across the disc), closed form via the circular-segment integrals."""

    def A(u):  # integral of 2 sqrt(r^2 - u^2)
        return u * math.sqrt(r * r - u * u) + r * r * math.asin(u / r)

    def B(u):  # integral of 2 u sqrt(r^2 - u^2)
        return -2.0 / 3.0 * (r * r - u * u) ** 1.5

    def C(u):  # integral of 2 u^2 sqrt(r^2 - u^2)
        return 0.25 * (u * (2 * u * u - r * r) * math.sqrt(r * r - u * u) + r**4 * math.asin(u / r))

    h = float(np.clip(-a / b, -r, r)) if b > 0 else -r
    f = a * (A(r) - A(h)) + b * (B(r) - B(h))
    m = a * (B(r) - B(h)) + b * (C(r) - C(h))
    return f, m


def test_default_stiffness_gives_one_newton_at_two_millimetres(slab) -> None:
    X = make_pose(_down(), [0.003, -0.004, -0.002])  # face 2 mm into the skin, level
    bc = brush_contact(X, slab, TOOL)
    assert bc.force[0] == pytest.approx(1.0, rel=1e-4)
    assert bc.max_compression[0] == pytest.approx(0.002, abs=1e-7)
    assert np.all(bc.touching)  # every bristle, the rim ring included
    np.testing.assert_allclose(bc.centre_T[0, :2], 0.0, atol=2e-5)  # uniform: the centre
    np.testing.assert_allclose(bc.torque_T[0], 0.0, atol=3e-5)  # = F x centre offset
    # the patch lies on the skin plane, inside the disc around the TCP
    p, rows = bc.patch_points_B()
    assert len(p) == bc.grid.size and np.all(rows == 0)
    np.testing.assert_allclose(p[:, 2], 0.0, atol=1e-6)
    assert np.max(np.hypot(p[:, 0] - 0.003, p[:, 1] + 0.004)) <= R + 1e-6


def test_force_is_linear_and_zero_above_the_skin(slab) -> None:
    Xs = np.stack([make_pose(_down(), [0, 0, -d]) for d in (-0.001, 0.0005, 0.001, 0.003)])
    bc = brush_contact(Xs, slab, TOOL)
    np.testing.assert_allclose(bc.force, [0.0, 0.25, 0.5, 1.5], rtol=1e-4, atol=1e-9)
    assert list(bc.in_contact) == [False, True, True, True]
    # 1 mm above: the skin is seen ahead of the face, 1 mm away
    np.testing.assert_allclose(bc.gap[0], 0.001, atol=1e-6)


@pytest.mark.parametrize("tilt_deg", [20.0, 35.0])
@pytest.mark.parametrize("centre_depth", [0.001, 0.004, 0.01])
def test_tilted_brush_on_a_plane_matches_the_segment_integral(slab, tilt_deg, centre_depth):
    """Tilted by theta, the compression along the bristles is (depth + u sin theta) / cos
    theta across the disc: partial contact (a segment) or full contact, closed form."""
    th = math.radians(tilt_deg)
    az = 0.7
    X = make_pose(_down(th, az), [0.0, 0.0, -centre_depth])
    bc = brush_contact(X, slab, TOOL, pitch=FINE)
    a, b = centre_depth / math.cos(th), math.tan(th)
    f, m = _segment_integrals(a, b, R)
    assert bc.force[0] == pytest.approx(K * f, rel=0.01)
    assert bc.max_compression[0] == pytest.approx(a + b * R, rel=1e-4)
    # the centre of pressure lies on the deep side, at m / f from the axis
    centre = bc.centre_T[0, :2]
    assert np.linalg.norm(centre) == pytest.approx(m / f, rel=0.01, abs=5e-5)
    # torque = r x (0, 0, -f): perpendicular to the centre's direction, |tau| = F |centre|
    tau = bc.torque_T[0]
    assert np.linalg.norm(tau) == pytest.approx(bc.force[0] * np.linalg.norm(centre), rel=1e-6)
    assert abs(tau[:2] @ centre) < 1e-9


def test_full_contact_torque_closed_form(slab) -> None:
    """Fully in contact, tilted by theta: F = k pi R^2 depth / cos theta, |tau| = k tan theta
    pi R^4 / 4 (the linear part of the compression)."""
    th = math.radians(20.0)
    X = make_pose(_down(th, 0.0), [0.0, 0.0, -0.01])
    bc = brush_contact(X, slab, TOOL, pitch=FINE)
    assert bc.force[0] == pytest.approx(K * math.pi * R**2 * 0.01 / math.cos(th), rel=1e-3)
    want = K * math.tan(th) * math.pi * R**4 / 4
    assert np.linalg.norm(bc.torque_T[0]) == pytest.approx(want, rel=0.01)


@pytest.fixture(scope="module")
def bump():
    """A convex bump: a 10 mm-radius sphere (the nose tip) at the origin."""
    return skin_from_mesh(*sphere_mesh(0.010), closed=True, source="sphere")


@pytest.mark.parametrize("depth", [0.001, 0.003, 0.006])
def test_sphere_force_is_stiffness_times_cap_volume(bump, depth) -> None:
    """On a sphere of radius rho pressed ``depth`` in: F = k * cap volume
    = k pi depth^2 (rho - depth / 3) (contact radius sqrt(2 rho depth - depth^2) < R)."""
    rho = 0.010
    X = make_pose(_down(), [0.0, 0.0, rho - depth])
    bc = brush_contact(X, bump, TOOL, pitch=FINE)
    assert bc.force[0] == pytest.approx(K * math.pi * depth**2 * (rho - depth / 3), rel=0.02)
    assert bc.max_compression[0] == pytest.approx(depth, abs=1e-5)
    p, _ = bc.patch_points_B()
    a = math.sqrt(2 * rho * depth - depth**2)
    assert np.max(np.hypot(p[:, 0], p[:, 1])) <= a + 1e-4  # the patch is the cap
    np.testing.assert_allclose(np.linalg.norm(p, axis=1), rho, atol=5e-5)  # on the sphere


def test_concave_bowl_is_touched_by_the_rim_first() -> None:
    """In a bowl of radius rho (the orbit), the rim touches first; the compression is
    delta_rim - sag(R) + sag(r), sag(r) = rho - sqrt(rho^2 - r^2): closed form."""
    rho, rim = 0.030, 0.002
    V, T = bowl_mesh(rho, 0.026)
    skin = skin_from_mesh(V, T, closed=False, source="bowl")
    sag = lambda r: rho - math.sqrt(rho**2 - r**2)  # noqa: E731
    face = sag(R) - rim  # face plane height: the rim is 2 mm into the skin
    X = make_pose(_down(), [0.0, 0.0, face])
    bc = brush_contact(X, skin, TOOL, pitch=FINE)
    r0 = math.sqrt(rho**2 - (rho - face) ** 2)  # where the bowl crosses the face plane

    def G(r):  # integral of (sag(r) - face) 2 pi r dr
        return math.pi * r**2 * (rho - face) + 2 * math.pi / 3 * (rho**2 - r**2) ** 1.5

    assert bc.force[0] == pytest.approx(K * (G(R) - G(r0)), rel=0.02)
    assert bc.max_compression[0] == pytest.approx(rim, rel=0.01)
    r_touch = np.hypot(*bc.grid.xy[bc.touching[0]].T)
    assert r_touch.min() >= r0 - FINE  # the centre stays free
    assert not bc.touching[0][np.hypot(*bc.grid.xy.T) < r0 - FINE].any()


def test_offset_for_force_solves_the_piecewise_linear_press(slab, bump) -> None:
    Xs = np.stack(
        [
            make_pose(_down(math.radians(30), 0.3), [0, 0, 0.012]),  # rim 2 mm above, tilted
            make_pose(_down(), [0, 0, 0.012]),  # 2 mm above the bump, level
        ]
    )
    for skin, X in ((slab, Xs[0]), (bump, Xs[1])):
        bc = brush_contact(X, skin, TOOL, ahead=0.03)
        for F in (0.3, 1.0, 2.5):
            d = bc.offset_for_force(F)
            assert np.isfinite(d[0]) and d[0] > 0
            assert bc.force_at_offset(d)[0] == pytest.approx(F, rel=1e-9)
            # and for real: move the pose, cast again
            X2 = X.copy()
            X2[:3, 3] += d[0] * X[:3, 2]
            assert brush_contact(X2, skin, TOOL).force[0] == pytest.approx(F, rel=2e-3)
        c = bc.offset_for_compression(0.004)
        X3 = X.copy()
        X3[:3, 3] += c[0] * X[:3, 2]
        assert brush_contact(X3, skin, TOOL).max_compression[0] == pytest.approx(0.004, abs=2e-6)
    # a move beyond the look-ahead is not answered (skin farther than it is not seen)
    far = brush_contact(make_pose(_down(), [0, 0, 0.015]), slab, TOOL, ahead=0.02)
    assert np.isfinite(far.offset_for_force(0.3)[0])
    assert np.isnan(far.offset_for_force(20.0)[0])  # would need 15 mm + 50 mm
    # no skin ahead: NaN, not a guess
    gap = np.full((1, 5), np.inf)
    assert np.isnan(offset_for_force(gap, np.ones(5), 1.0)[0])


def test_far_and_buried_poses(slab) -> None:
    """A pose far from the skin is not cast (all gaps inf); one whose whole brush is inside
    the closed skin is at least the bristle length deep."""
    Xs = np.stack([make_pose(_down(), [0, 0, 0.2]), make_pose(_down(), [0, 0, -0.045])])
    bc = brush_contact(Xs, slab, TOOL)
    assert np.all(np.isinf(bc.gap[0])) and bc.force[0] == 0.0
    assert np.all(bc.compression[1] >= TOOL.brush_length - 1e-9)


def test_cloud_skin_follows_a_sampled_sphere() -> None:
    """The range-map mesh of a noisy cloud of a 9 cm sphere cap lies on the sphere, and the
    brush pressed on it gives the force of the true sphere (within the noise)."""
    rng = np.random.default_rng(1)
    n = 60000
    d = rng.normal(size=(n, 3))
    d /= np.linalg.norm(d, axis=1)[:, None]
    d = d[d[:, 2] > 0.5]
    P = 0.09 * d + rng.normal(scale=0.0002, size=d.shape)
    skin = skin_from_cloud(P, d)
    r = np.linalg.norm(skin.vertices[np.unique(skin.faces)], axis=1)
    assert np.sqrt(np.mean((r - 0.09) ** 2)) < 2e-4
    X = make_pose(_down(), [0, 0, 0.09 - 0.002])  # 2 mm into the sphere's top
    f = brush_contact(X, skin, TOOL).force[0]
    ref = K * math.pi * 0.002**2 * (0.09 - 0.002 / 3)  # cap of the sphere (contact r < R)
    assert f == pytest.approx(ref, rel=0.1)


@pytest.mark.parametrize(
    ("kw", "field"),
    [
        ({"bristle_stiffness": -1.0}, "bristle_stiffness"),
        ({"bristle_stiffness": 0.0}, "bristle_stiffness"),
        ({"brush_radius": 0.0}, "brush_radius"),
        ({"force_min": 3.0}, "force_min"),
        ({"force_min": 1.5, "force_max": 1.0}, "force_min"),
        ({"force_target": 3.0}, "force_target"),
        ({"bristle_max_deflection": 0.0}, "bristle_max_deflection"),
        ({"bristle_max_deflection": 0.05}, "bristle_max_deflection"),
        ({"bristle_stiffness": float("nan")}, "bristle_stiffness"),
    ],
)
def test_bad_tool_parameters_are_refused_naming_the_field(kw, field) -> None:
    with pytest.raises(ToolConfigError, match=rf"ToolConfig\.{field}"):
        ToolConfig(**kw)


def test_bad_model_input_is_refused(slab) -> None:
    with pytest.raises(ContactModelError, match="X_BT"):
        brush_contact(np.eye(3), slab, TOOL)
    with pytest.raises(ContactModelError, match="pitch"):
        bristle_grid(0.02, 0.0)
    with pytest.raises(ContactModelError, match="brush_radius"):
        brush_contact(np.eye(4), slab, TOOL, grid=bristle_grid(0.015))
    with pytest.raises(SkinError, match="faces"):
        skin_from_mesh(np.zeros((3, 3)), np.zeros((0, 3), int))


def test_truth_skin_is_the_obj_moved_to_the_base_frame(tmp_path) -> None:
    """skin_from_truth reads truth.json's mesh (OBJ in {H}) and moves it by T_base_head; a
    capture without ground truth is refused naming the file."""
    import json

    from facewash.contact.skin import skin_from_truth
    from facewash.io.capture import CaptureError

    V, F = sphere_mesh(0.05, resolution=20)
    with open(tmp_path / "head.obj", "w") as f:
        f.writelines(f"v {x} {y} {z}\n" for x, y, z in V)
        f.writelines(f"f {a + 1}/1 {b + 1}/1 {c + 1}/1\n" for a, b, c in F)
    X_BH = make_pose(_down(), [0.5, 0.0, 0.3])
    doc = {
        "format": "facewash.truth/1",
        "T_base_head": X_BH.tolist(),
        "landmarks_base": np.zeros((468, 3)).tolist(),
        "mesh": "head.obj",
    }
    (tmp_path / "truth.json").write_text(json.dumps(doc))
    skin = skin_from_truth(tmp_path)
    np.testing.assert_allclose(skin.vertices, V @ X_BH[:3, :3].T + X_BH[:3, 3], atol=1e-12)
    assert skin.closed and len(skin.faces) == len(F)
    # a brush 2 mm into the top of the moved sphere (its top is at z_B = 0.35 m)
    X = make_pose(_down(), [0.5, 0.0, 0.3 + 0.05 - 0.002])
    assert brush_contact(X, skin, TOOL).max_compression[0] == pytest.approx(0.002, abs=1e-4)
    (tmp_path / "truth.json").unlink()
    with pytest.raises(CaptureError, match="truth.json"):
        skin_from_truth(tmp_path)
