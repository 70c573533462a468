"""A textured, metric, closed human head for the digital twin.

The face surface comes from one photo: MediaPipe Face Mesh (static image mode) gives the 468
landmarks and their image positions; their 3D output is Procrustes-aligned to the metric
canonical face model (``facewash/data/canonical_face_model.obj``: MediaPipe landmark order,
centimetres, with its triangulation) and blended with it (``photo_weight``), so the face keeps a
plausible metric shape with some of the person's individuality. The face-oval boundary is then
extended by rings onto a skull (an ellipsoid smoothly united with a neck cylinder; no ears),
the closed mesh is Loop-subdivided (depth and curvature are smooth, not faceted), mildly
deformed with a seeded smooth radial field, and scaled so that the cheekbone contour points
(landmarks 234 and 454) are ``scale`` metres apart.

Texture: the photo (cropped to the face, upsampled) with each landmark's image position as its
texture coordinate; skull triangles use uniform hair or skin colour patches sampled from the
photo. Ground truth: the mesh itself and ``landmarks_H`` = the 468 landmark vertices of the
subdivided surface (exactly on it).

Head frame {H}: origin at the canonical-model origin (the head centre), x to the person's left,
y up, z out of the face. All lengths in metres.
"""

from __future__ import annotations

import hashlib
import json
import os
import shutil
import tempfile
from dataclasses import dataclass
from importlib import resources
from pathlib import Path

import cv2
import numpy as np

__all__ = [
    "HeadError",
    "HeadModel",
    "generate_head",
    "canonical_face_model",
    "detect_face_landmarks",
    "loop_subdivide",
    "write_obj",
    "HEAD_VERSION",
]

HEAD_VERSION = 9  # bump when the generator changes (part of the cache key)
N_LANDMARKS = 468
# Face-contour landmarks at the cheekbones (person's right, person's left).
CHEEK_RIGHT, CHEEK_LEFT = 234, 454
CM = 0.01
_UV_PULL = 0.12  # texture pull-in at the face oval (fraction of its radius)


class HeadError(ValueError):
    """The head cannot be generated (e.g. no face in the photo); the message says why."""


@dataclass(frozen=True)
class HeadModel:
    """A closed textured head mesh in {H} (metres).

    ``vertices`` (N,3) m; ``faces`` (M,3) vertex indices, counter-clockwise seen from outside;
    ``uv`` (M,3,2) per-corner texture coordinates in [0,1] (OBJ convention: v up);
    ``normals`` (N,3) outward unit vertex normals; ``texture`` (h,w,3) uint8 RGB;
    ``face_mask`` (M,) True for triangles of the photo-textured face surface;
    ``landmarks_H`` (468,3) m, MediaPipe order, vertices ``0..467`` of the mesh;
    ``obj_path``/``mtl_path``/``png_path`` the cached files (OBJ in {H}, metres).
    """

    vertices: np.ndarray
    faces: np.ndarray
    uv: np.ndarray
    normals: np.ndarray
    texture: np.ndarray
    face_mask: np.ndarray
    landmarks_H: np.ndarray
    obj_path: Path
    mtl_path: Path
    png_path: Path


# ----------------------------------------------------------------------------- inputs
def canonical_face_model() -> tuple[np.ndarray, np.ndarray]:
    """MediaPipe's canonical face model: vertices (468,3) in cm ({H} axes) and faces (898,3)."""
    path = Path(str(resources.files("facewash.data").joinpath("canonical_face_model.obj")))
    V, F = [], []
    for line in path.read_text().splitlines():
        s = line.split()
        if not s:
            continue
        if s[0] == "v":
            V.append([float(x) for x in s[1:4]])
        elif s[0] == "f":
            F.append([int(t.split("/")[0]) - 1 for t in s[1:4]])
    V, F = np.array(V), np.array(F, dtype=np.int64)
    if V.shape != (N_LANDMARKS, 3):
        raise HeadError(f"{path}: expected 468 vertices, got {V.shape[0]}")
    return V, F


def detect_face_landmarks(rgb: np.ndarray) -> np.ndarray:
    """Run MediaPipe Face Mesh (static image mode) on an RGB uint8 image.

    Returns (468,3): x, y in pixels (OpenCV convention) and z in pixels (MediaPipe's relative
    depth scaled by the image width; smaller = closer to the camera). Raises ``HeadError``
    unless exactly one face is found.
    """
    import mediapipe as mp

    if rgb.ndim != 3 or rgb.shape[2] != 3 or rgb.dtype != np.uint8:
        raise HeadError(f"photo must be an (H,W,3) uint8 RGB image, got {rgb.shape} {rgb.dtype}")
    with mp.solutions.face_mesh.FaceMesh(
        static_image_mode=True, max_num_faces=2, refine_landmarks=False
    ) as fm:
        res = fm.process(np.ascontiguousarray(rgb))
    n = 0 if res.multi_face_landmarks is None else len(res.multi_face_landmarks)
    if n != 1:
        raise HeadError(f"photo: MediaPipe Face Mesh found {n} faces, need exactly one")
    h, w = rgb.shape[:2]
    lm = res.multi_face_landmarks[0].landmark
    # MediaPipe normalises x by width and y by height; pixel centres are at integers.
    return np.array([[p.x * w - 0.5, p.y * h - 0.5, p.z * w] for p in lm])


def _similarity_align(P: np.ndarray, Q: np.ndarray) -> np.ndarray:
    """Umeyama: the similarity transform of P (N,3) best matching Q (N,3); returns P mapped."""
    mp_, mq = P.mean(0), Q.mean(0)
    A, B = P - mp_, Q - mq
    U, S, Vt = np.linalg.svd(B.T @ A)
    D = np.diag([1.0, 1.0, np.sign(np.linalg.det(U @ Vt))])
    R = U @ D @ Vt
    s = np.trace(np.diag(S) @ D) / (A**2).sum()
    return (s * (R @ A.T)).T + mq


# ----------------------------------------------------------------------------- mesh tools
def _boundary_loop(F: np.ndarray) -> np.ndarray:
    """The single boundary loop of a disc mesh, ordered so the interior is on its left."""
    E = np.concatenate([F[:, [0, 1]], F[:, [1, 2]], F[:, [2, 0]]])
    key = np.sort(E, axis=1)
    _, inv, cnt = np.unique(key, axis=0, return_inverse=True, return_counts=True)
    bd = E[cnt[inv.ravel()] == 1]  # directed boundary edges (interior on the left)
    nxt = {int(a): int(b) for a, b in bd}
    if len(nxt) != len(bd):
        raise HeadError("face mesh boundary is not a simple loop")
    start = int(bd[0, 0])
    loop = [start]
    while nxt[loop[-1]] != start:
        loop.append(nxt[loop[-1]])
        if len(loop) > len(bd):
            raise HeadError("face mesh has more than one boundary loop")
    if len(loop) != len(bd):
        raise HeadError("face mesh has more than one boundary loop")
    return np.array(loop)


def loop_subdivide(
    V: np.ndarray, F: np.ndarray, uv: np.ndarray | None = None
) -> tuple[np.ndarray, np.ndarray, np.ndarray | None]:
    """One step of Loop subdivision of a closed triangle mesh.

    Old vertices keep their indices (moved by the Loop vertex rule), edge vertices follow.
    ``uv`` (M,3,2) per-corner attributes are subdivided linearly within each triangle.
    Returns (V', F', uv').
    """
    M = len(F)
    E = np.concatenate([F[:, [0, 1]], F[:, [1, 2]], F[:, [2, 0]]])  # edge j of tri t at j*M+t
    key = np.sort(E, axis=1)
    ue, inv, cnt = np.unique(key, axis=0, return_inverse=True, return_counts=True)
    inv = inv.ravel()
    if np.any(cnt != 2):
        raise HeadError("loop_subdivide: mesh is not closed and manifold")
    opp = np.concatenate([F[:, 2], F[:, 0], F[:, 1]])  # vertex opposite each directed edge
    opp_sum = np.zeros((len(ue), 3))
    np.add.at(opp_sum, inv, V[opp])
    Ve = 0.375 * (V[ue[:, 0]] + V[ue[:, 1]]) + 0.125 * opp_sum
    nb_sum = np.zeros_like(V)
    val = np.zeros(len(V))
    np.add.at(nb_sum, ue[:, 0], V[ue[:, 1]])
    np.add.at(nb_sum, ue[:, 1], V[ue[:, 0]])
    np.add.at(val, ue[:, 0], 1.0)
    np.add.at(val, ue[:, 1], 1.0)
    beta = np.where(val > 3, 3.0 / (8.0 * np.maximum(val, 1)), 3.0 / 16.0)
    Vo = (1.0 - val * beta)[:, None] * V + beta[:, None] * nb_sum
    n = len(V)
    m01, m12, m20 = (n + inv[j * M : (j + 1) * M] for j in range(3))
    a, b, c = F[:, 0], F[:, 1], F[:, 2]
    F2 = np.concatenate(
        [
            np.stack([a, m01, m20], 1),
            np.stack([b, m12, m01], 1),
            np.stack([c, m20, m12], 1),
            np.stack([m01, m12, m20], 1),
        ]
    )
    uv2 = None
    if uv is not None:
        ua, ub, uc = uv[:, 0], uv[:, 1], uv[:, 2]
        u01, u12, u20 = (ua + ub) / 2, (ub + uc) / 2, (uc + ua) / 2
        uv2 = np.concatenate(
            [
                np.stack([ua, u01, u20], 1),
                np.stack([ub, u12, u01], 1),
                np.stack([uc, u20, u12], 1),
                np.stack([u01, u12, u20], 1),
            ]
        )
    return np.concatenate([Vo, Ve]), F2, uv2


def vertex_normals(V: np.ndarray, F: np.ndarray) -> np.ndarray:
    """Area-weighted unit vertex normals (N,3) of a triangle mesh (CCW = outward)."""
    fn = np.cross(V[F[:, 1]] - V[F[:, 0]], V[F[:, 2]] - V[F[:, 0]])
    N = np.zeros_like(V)
    for j in range(3):
        np.add.at(N, F[:, j], fn)
    return N / np.maximum(np.linalg.norm(N, axis=1, keepdims=True), 1e-12)


def write_obj(
    path: Path, V: np.ndarray, F: np.ndarray, uv: np.ndarray, N: np.ndarray, mtl_name: str
) -> None:
    """Write an OBJ with per-corner texture coordinates and per-vertex normals."""
    uv_flat = np.round(uv.reshape(-1, 2), 6)
    uniq, uv_idx = np.unique(uv_flat, axis=0, return_inverse=True)
    uv_idx = uv_idx.ravel().reshape(-1, 3) + 1
    Fi = F + 1
    lines = [f"mtllib {mtl_name}", "o head"]
    lines += [f"v {x:.7f} {y:.7f} {z:.7f}" for x, y, z in V]
    lines += [f"vt {u:.6f} {v:.6f}" for u, v in uniq]
    lines += [f"vn {x:.6f} {y:.6f} {z:.6f}" for x, y, z in N]
    lines.append("usemtl skin")
    lines += [
        f"f {a}/{ta}/{a} {b}/{tb}/{b} {c}/{tc}/{c}"
        for (a, b, c), (ta, tb, tc) in zip(Fi, uv_idx, strict=True)
    ]
    path.write_text("\n".join(lines) + "\n")


# ----------------------------------------------------------------------------- skull
# Skull and neck in canonical-model centimetres ({H} axes).
_SKULL_C = np.array([0.0, 3.0, -3.6])  # ellipsoid centre = ray centre of the skull rings
_SKULL_AX = np.array([7.9, 10.6, 9.9])  # ellipsoid semi-axes x, y, z
_NECK = (0.0, -4.2, 5.6, -24.0, 4.0)  # axis x, axis z, radius, bottom y, top y
_BLEND_K = 2.5  # smooth-union radius


def _skull_sdf(p: np.ndarray) -> np.ndarray:
    q = (p - _SKULL_C) / _SKULL_AX
    k0 = np.linalg.norm(q, axis=-1)
    k1 = np.linalg.norm(q / _SKULL_AX, axis=-1)
    d_e = k0 * (k0 - 1.0) / np.maximum(k1, 1e-9)
    nx, nz, nr, yb, yt = _NECK
    rad = np.hypot(p[..., 0] - nx, p[..., 2] - nz) - nr
    d_n = np.maximum(rad, np.maximum(yb - p[..., 1], p[..., 1] - yt))
    h = np.clip(0.5 + 0.5 * (d_n - d_e) / _BLEND_K, 0.0, 1.0)
    return d_n * (1 - h) + d_e * h - _BLEND_K * h * (1 - h)


def _skull_radius(d: np.ndarray) -> np.ndarray:
    """Distance (cm) from the skull centre to the skull/neck surface along unit rays d (N,3)."""
    lo, hi = np.zeros(len(d)), np.full(len(d), 60.0)
    for _ in range(50):
        mid = 0.5 * (lo + hi)
        inside = _skull_sdf(_SKULL_C + mid[:, None] * d) < 0
        lo, hi = np.where(inside, mid, lo), np.where(inside, hi, mid)
    return 0.5 * (lo + hi)


def _close_head(V_face: np.ndarray, F_face: np.ndarray, n_rings: int) -> tuple:
    """Extend the face oval by rings onto the skull; returns (V, F, is_face, loop)."""
    loop = _boundary_loop(F_face)
    d0 = V_face[loop] - _SKULL_C
    r0 = np.linalg.norm(d0, axis=1)
    u0 = d0 / r0[:, None]
    alpha0 = np.arccos(np.clip(u0[:, 2], -1, 1))  # polar angle from +z (the face direction)
    beta = np.arctan2(u0[:, 1], u0[:, 0])  # azimuth about z
    s0 = r0 / _skull_radius(u0)
    V = [V_face]
    n_face = len(V_face)
    nL = len(loop)
    ring_idx = [loop]
    for k in range(1, n_rings + 1):
        t = (k / (n_rings + 1)) ** 1.15
        alpha = alpha0 + t * (np.pi - alpha0)
        u = np.stack([np.sin(alpha) * np.cos(beta), np.sin(alpha) * np.sin(beta), np.cos(alpha)], 1)
        w = np.clip(1.0 - t / 0.35, 0.0, 1.0) ** 2  # face-to-skull radius blend
        r = _skull_radius(u) * (1.0 + (s0 - 1.0) * w)
        base = n_face + (k - 1) * nL
        V.append(_SKULL_C + r[:, None] * u)
        ring_idx.append(np.arange(base, base + nL))
    pole = n_face + n_rings * nL
    pole_dir = np.array([[0.0, 0.0, -1.0]])
    V.append(_SKULL_C + _skull_radius(pole_dir)[:, None] * pole_dir)
    V = np.concatenate(V)
    F = [F_face]
    for k in range(n_rings):
        a, b = ring_idx[k], ring_idx[k + 1]
        a1, b1 = np.roll(a, -1), np.roll(b, -1)
        F += [np.stack([a, b, a1], 1), np.stack([a1, b, b1], 1)]
    last = ring_idx[-1]
    F.append(np.stack([last, np.full(nL, pole), np.roll(last, -1)], 1))
    F = np.concatenate(F)
    # Orient skull triangles outward (the skull is star-shaped about _SKULL_C).
    sk = np.arange(len(F_face), len(F))
    tri = V[F[sk]]
    n = np.cross(tri[:, 1] - tri[:, 0], tri[:, 2] - tri[:, 0])
    flip = np.einsum("ij,ij->i", n, tri.mean(1) - _SKULL_C) < 0
    F[sk[flip]] = F[sk[flip]][:, ::-1]
    is_face = np.zeros(len(F), bool)
    is_face[: len(F_face)] = True
    return V, F, is_face, loop


# ----------------------------------------------------------------------------- texture
def _median_patch(img: np.ndarray, xy: np.ndarray, half: int) -> np.ndarray:
    h, w = img.shape[:2]
    cols = []
    for x, y in np.atleast_2d(xy):
        x0, y0 = (
            int(np.clip(round(x), half, w - half - 1)),
            int(np.clip(round(y), half, h - half - 1)),
        )
        cols.append(img[y0 - half : y0 + half + 1, x0 - half : x0 + half + 1].reshape(-1, 3))
    return np.median(np.concatenate(cols), axis=0)


def _build_texture(
    photo: np.ndarray, px: np.ndarray, oval: np.ndarray
) -> tuple[np.ndarray, np.ndarray, dict]:
    """Crop/upsample the photo around the face; add hair and skin patches.

    The face periphery's texture coordinates are pulled towards the nose (by ``_UV_PULL`` at
    the oval: MediaPipe's contour points sit on the very edge of the face, where the photo
    may already show background).
    Returns (texture, uv_face (468,2), patch uv by name)."""
    h, w = photo.shape[:2]
    face_w = np.linalg.norm(px[CHEEK_LEFT, :2] - px[CHEEK_RIGHT, :2])
    lo = np.floor(px[:, :2].min(0) - 0.35 * face_w).astype(int)
    hi = np.ceil(px[:, :2].max(0) + 0.35 * face_w).astype(int)
    lo, hi = np.maximum(lo, 0), np.minimum(hi, [w - 1, h - 1])
    crop = photo[lo[1] : hi[1] + 1, lo[0] : hi[0] + 1]
    up = max(1.0, 512.0 / max(crop.shape[:2]))
    cw, ch = int(round(crop.shape[1] * up)), int(round(crop.shape[0] * up))
    crop = cv2.resize(crop, (cw, ch), interpolation=cv2.INTER_CUBIC)
    sx, sy = cw / (hi[0] - lo[0] + 1), ch / (hi[1] - lo[1] + 1)
    # Colours: skin from the cheeks and forehead, hair from above the forehead.
    skin = _median_patch(photo, px[[50, 280, 123, 352, 151, 9], :2], 3)
    top = px[10, :2] + 0.22 * (px[10, :2] - px[152, :2])
    hair = _median_patch(photo, top, 4)
    if np.linalg.norm(hair - skin) < 40 or hair.mean() > 170:
        hair = np.array([62.0, 44.0, 32.0])  # implausible sample: dark brown
    strip = 48
    tex = np.zeros((ch + strip, cw, 3), np.uint8)
    tex[:ch] = crop
    tex[ch:, : cw // 2] = np.clip(hair, 0, 255).astype(np.uint8)
    tex[ch:, cw // 2 :] = np.clip(skin, 0, 255).astype(np.uint8)
    H, W = tex.shape[:2]
    # Image pixel (OpenCV) -> crop pixel -> OBJ uv (v up, pixel centres at +0.5).
    cx = (px[:, 0] - lo[0] + 0.5) * sx
    cy = (px[:, 1] - lo[1] + 0.5) * sy
    # Compress the lower periphery radially about the nose tip: factor 1 - k w rho^2, rho =
    # radius relative to the oval at the same angle, w ramps from 0 at the eyes to 1 a bit
    # lower (jaw and chin, where the photo shows background or collar past the contour).
    c0 = np.array([cx[4], cy[4]])
    rx, ry = cx - c0[0], cy - c0[1]
    r, ang = np.hypot(rx, ry), np.arctan2(ry, rx)
    order = np.argsort(ang[oval])
    a_o, r_o = ang[oval][order], r[oval][order]
    r_oval = np.interp(ang, a_o, r_o, period=2 * np.pi)
    rho = np.clip(r / np.maximum(r_oval, 1e-9), 0.0, 1.0)
    y_eye, y_chin = cy[[33, 263]].mean(), cy[152]
    w = np.clip((cy - y_eye) / (0.3 * (y_chin - y_eye)), 0.0, 1.0)
    f = 1.0 - _UV_PULL * w * rho**2
    cx, cy = c0[0] + f * rx, c0[1] + f * ry
    uv_face = np.stack([cx / W, 1.0 - cy / H], 1)
    patches = {
        "hair": np.array([(cw // 4 + 0.5) / W, 1.0 - (ch + strip / 2) / H]),
        "skin": np.array([(3 * cw // 4 + 0.5) / W, 1.0 - (ch + strip / 2) / H]),
    }
    return tex, uv_face, patches


# ----------------------------------------------------------------------------- main
def _deform_field(P: np.ndarray, amplitude: float, seed: int) -> np.ndarray:
    """Smooth random scalar field (m) on points P (N,3) m: a few seeded plane waves."""
    rng = np.random.default_rng(seed)
    out = np.zeros(len(P))
    n = 6
    for _ in range(n):
        k = rng.normal(size=3)
        k /= np.linalg.norm(k)
        lam = rng.uniform(0.08, 0.2)
        out += np.sin(2 * np.pi * (P @ k) / lam + rng.uniform(0, 2 * np.pi))
    return amplitude * out / np.sqrt(n / 2)


def _cache_key(photo: np.ndarray, params: dict) -> str:
    h = hashlib.sha256(np.ascontiguousarray(photo).tobytes())
    h.update(json.dumps(params, sort_keys=True).encode())
    return h.hexdigest()[:16]


def default_cache_dir() -> Path:
    """``$FACEWASH_CACHE`` or ``~/.cache/facewash`` (``heads/`` below it)."""
    root = os.environ.get("FACEWASH_CACHE")
    return Path(root) if root else Path.home() / ".cache" / "facewash"


def generate_head(
    photo: np.ndarray | None = None,
    scale: float = 0.14,
    deform: float = 0.0,
    seed: int = 0,
    cache_dir: str | Path | None = None,
    photo_weight: float = 0.75,
    n_rings: int = 12,
    subdivisions: int = 2,
) -> HeadModel:
    """Generate (or load from the cache) the textured closed head.

    ``photo``: RGB uint8 face photo (default ``skimage.data.astronaut()``); ``scale``: distance
    (m) between the cheekbone contour landmarks 234 and 454; ``deform``: amplitude (in units of
    ~4 mm) of a smooth seeded radial shape deformation (0 = none); ``seed``: its seed;
    ``photo_weight`` in [0,1]: how much of the photo's 3D landmark shape replaces the canonical
    shape; ``n_rings``: rings from the face oval to the back of the head; ``subdivisions``:
    Loop subdivision steps. Files (``head.obj``/``head.mtl``/``head.png``/``head.npz``) are
    cached under ``cache_dir`` (default :func:`default_cache_dir`) ``/heads/<key>/``.
    """
    if not (0.08 <= scale <= 0.25):
        raise HeadError(f"generate_head: scale={scale} m outside [0.08, 0.25]")
    if not (0.0 <= photo_weight <= 1.0):
        raise HeadError(f"generate_head: photo_weight={photo_weight} outside [0, 1]")
    if not (0.0 <= deform <= 3.0):
        raise HeadError(f"generate_head: deform={deform} outside [0, 3]")
    if photo is None:
        import skimage.data

        photo = skimage.data.astronaut()
    photo = np.asarray(photo)
    if photo.ndim != 3 or photo.shape[2] not in (3, 4) or photo.dtype != np.uint8:
        raise HeadError(f"photo must be (H,W,3) uint8 RGB, got {photo.shape} {photo.dtype}")
    photo = np.ascontiguousarray(photo[:, :, :3])
    params = dict(
        v=HEAD_VERSION,
        scale=round(float(scale), 6),
        deform=round(float(deform), 6),
        seed=int(seed) if deform > 0 else 0,  # the seed only matters with a deformation
        photo_weight=round(float(photo_weight), 6),
        n_rings=int(n_rings),
        subdivisions=int(subdivisions),
    )
    key = _cache_key(photo, params)
    root = Path(cache_dir) if cache_dir is not None else default_cache_dir()
    folder = root / "heads" / key
    if (folder / "head.npz").is_file():
        try:
            return _load_cached(folder)
        except (OSError, KeyError, ValueError):
            pass  # a broken cache entry is regenerated below
    model = _generate(photo, params)
    return _store(model, root / "heads", key)


def _generate(photo: np.ndarray, p: dict) -> dict:
    px = detect_face_landmarks(photo)
    Vc, Fc = canonical_face_model()
    # Photo landmarks in {H} axes: x right (person's left), y up, z towards the camera.
    P = np.stack([px[:, 0], -px[:, 1], -px[:, 2]], 1)
    P = _similarity_align(P, Vc)
    V_face = Vc + p["photo_weight"] * (P - Vc)
    # Orient the face triangles outward (+z at the nose tip).
    fn = np.cross(V_face[Fc[:, 1]] - V_face[Fc[:, 0]], V_face[Fc[:, 2]] - V_face[Fc[:, 0]])
    if fn[:, 2].sum() < 0:
        Fc = Fc[:, ::-1].copy()
    V, F, is_face, oval = _close_head(V_face, Fc, p["n_rings"])
    tex, uv_face, patches = _build_texture(photo, px, oval)
    uv = np.empty((len(F), 3, 2))
    uv[is_face] = uv_face[F[is_face]]
    cen = V[F].mean(1)
    hair = (~is_face) & ((cen[:, 1] > 1.5) | ((cen[:, 2] < -7.0) & (cen[:, 1] > -5.0)))
    uv[hair] = patches["hair"]
    uv[(~is_face) & ~hair] = patches["skin"]
    for _ in range(p["subdivisions"]):
        nF = len(F)
        V, F, uv = loop_subdivide(V, F, uv)
        is_face = np.tile(is_face, 4)
        assert len(F) == 4 * nF
    V = V * CM
    if p["deform"] > 0:
        c = _SKULL_C * CM
        d = V - c
        r = np.linalg.norm(d, axis=1, keepdims=True)
        V = V + (d / r) * _deform_field(V, 0.004 * p["deform"], p["seed"])[:, None]
    V = V * (p["scale"] / np.linalg.norm(V[CHEEK_LEFT] - V[CHEEK_RIGHT]))
    return dict(
        vertices=V,
        faces=F.astype(np.int64),
        uv=uv,
        normals=vertex_normals(V, F),
        texture=tex,
        face_mask=is_face,
        landmarks_H=V[:N_LANDMARKS].copy(),
    )


def _store(m: dict, heads_dir: Path, key: str) -> HeadModel:
    heads_dir.mkdir(parents=True, exist_ok=True)
    tmp = Path(tempfile.mkdtemp(prefix=f".{key}-", dir=heads_dir))
    write_obj(tmp / "head.obj", m["vertices"], m["faces"], m["uv"], m["normals"], "head.mtl")
    (tmp / "head.mtl").write_text(
        "newmtl skin\nKa 1 1 1\nKd 1 1 1\nKs 0.05 0.05 0.05\nNs 10\nmap_Kd head.png\n"
    )
    cv2.imwrite(str(tmp / "head.png"), cv2.cvtColor(m["texture"], cv2.COLOR_RGB2BGR))
    np.savez_compressed(tmp / "head.npz", **m)
    folder = heads_dir / key
    try:
        os.rename(tmp, folder)  # atomic; another process may have won the race
    except OSError:
        shutil.rmtree(tmp, ignore_errors=True)
    return _load_cached(folder)


def _load_cached(folder: Path) -> HeadModel:
    with np.load(folder / "head.npz") as z:
        d = {k: z[k] for k in z.files}
    for name in ("head.obj", "head.mtl", "head.png"):
        if not (folder / name).is_file():
            raise OSError(f"{folder / name} missing")
    return HeadModel(
        vertices=d["vertices"],
        faces=d["faces"],
        uv=d["uv"],
        normals=d["normals"],
        texture=d["texture"],
        face_mask=d["face_mask"],
        landmarks_H=d["landmarks_H"],
        obj_path=folder / "head.obj",
        mtl_path=folder / "head.mtl",
        png_path=folder / "head.png",
    )
