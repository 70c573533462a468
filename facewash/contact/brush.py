"""The round brush as a bed of bristles: where and how hard they meet the skin.

The model: the brush face is a disc of radius ``R = ToolConfig.brush_radius`` in the x-y plane
of the tool frame {T} (origin = TCP = centre of the undeformed face, z from the brush into the
skin). Each bristle is a straight line along +z_T through a point of the disc, rooted at the
brush base ``L = brush_length`` behind the face, and a linear spring along its axis: pushed
back by a compression ``c`` (m) it presses on the skin with the pressure ``k * c``
(``k = ToolConfig.bristle_stiffness``, N/m^3). The default ``k`` makes a uniform 2 mm
compression of the whole 20 mm-radius face give 1.0 N. The normal force along z_T is then
``F = k * V``, ``V`` the volume of skin that has entered the brush cylinder behind the
undeformed face (the displaced volume): a closed form for planes and spheres, used by the tests.

Bristles bend, slide and buckle; this model keeps them straight and linear, so it ignores
friction and the tangential force, and beyond ``bristle_max_deflection`` (where a real brush
buckles and its force saturates) it over-estimates the force (conservative for a force limit).

The disc is sampled by :func:`bristle_grid`: a sunflower (Vogel) spiral of equal-area points,
each standing for ``pi R^2 / G`` of the face, plus a ring of weightless points on the rim so
the deepest point and the touching patch include the edge. Per pose the skin along every
bristle line is found by one ray cast from the brush base (batched over all poses and bristles:
:meth:`facewash.contact.skin.SkinMesh.cast`). Units: m, N, N*m; poses 4x4 in {B}.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from facewash.contact.skin import SkinMesh
from facewash.robot.tool import ToolConfig

__all__ = [
    "ContactModelError",
    "BristleGrid",
    "bristle_grid",
    "BrushContact",
    "brush_contact",
    "gap_field",
    "offset_for_force",
    "DEFAULT_PITCH",
]

_GOLDEN = math.pi * (3.0 - math.sqrt(5.0))
# Default bristle spacing (m): 643 bristles on the 20 mm brush. On the demo plan against the true
# mesh, 1.0 / 1.5 / 2.0 mm give the same force maximum (1.53 / 1.54 / 1.54 N) and deepest point
# (9.58 / 9.56 / 9.58 mm: the rim ring is exact at any spacing); 1.0 mm costs twice the time.
DEFAULT_PITCH = 0.0015


class ContactModelError(ValueError):
    """Bad input to the brush model (names the argument or field)."""


@dataclass(frozen=True)
class BristleGrid:
    """Bristle positions ``xy`` (G,2) m in the face plane of {T} and the face area (m^2) each
    stands for, ``area`` (G,) (0 for the rim points); ``radius`` (m) of the disc."""

    xy: np.ndarray
    area: np.ndarray
    radius: float

    @property
    def size(self) -> int:
        return int(len(self.xy))


def bristle_grid(radius: float, pitch: float = DEFAULT_PITCH) -> BristleGrid:
    """Sample the brush face (disc of ``radius`` m) with bristles ``pitch`` m apart.

    ``round(pi r^2 / pitch^2)`` equal-area points on a sunflower spiral carry the face's area;
    ``ceil(2 pi r / pitch)`` weightless points on the rim (at exactly ``radius``) count for
    the touching patch and the deepest point only."""
    if not (np.isfinite(radius) and radius > 0):
        raise ContactModelError(f"brush radius={radius} m must be > 0")
    if not (np.isfinite(pitch) and 0 < pitch <= radius):
        raise ContactModelError(f"bristle pitch={pitch} m must be in (0, radius]")
    n = max(1, round(math.pi * radius**2 / pitch**2))
    k = np.arange(n)
    r = radius * np.sqrt((k + 0.5) / n)
    a = k * _GOLDEN
    inner = np.column_stack([r * np.cos(a), r * np.sin(a)])
    m = math.ceil(2 * math.pi * radius / pitch)
    b = 2 * math.pi * np.arange(m) / m
    rim = radius * np.column_stack([np.cos(b), np.sin(b)])
    area = np.concatenate([np.full(n, math.pi * radius**2 / n), np.zeros(m)])
    return BristleGrid(np.vstack([inner, rim]), area, float(radius))


def _check_poses(X_BT: np.ndarray) -> np.ndarray:
    X = np.asarray(X_BT, dtype=float)
    if X.ndim == 2:
        X = X[None]
    if X.ndim != 3 or X.shape[1:] != (4, 4) or not np.all(np.isfinite(X)):
        raise ContactModelError(f"X_BT: need finite (N,4,4) tool poses, got shape {X.shape}")
    return X


def gap_field(
    X_BT: np.ndarray,
    skin: SkinMesh,
    grid: BristleGrid,
    behind: float,
    ahead: float = 0.02,
    chunk: int = 2_000_000,
) -> np.ndarray:
    """Where the skin lies along each bristle line, (N,G) m along +z_T from the undeformed
    face: ``> 0`` the skin is that far ahead (no contact), ``< 0`` the bristle is compressed
    by ``-gap``. Rays start ``behind`` (m) behind the face (the brush base); a ray that starts
    inside the skin gives ``-behind`` (at least that deep); no skin within ``ahead`` (m)
    in front of the face gives ``+inf``."""
    X = _check_poses(X_BT)
    n, g = len(X), grid.size
    out = np.full((n, g), np.inf)
    reach = math.hypot(grid.radius, max(behind, ahead)) + 1e-4  # ball around every bristle line
    near = skin.distance(X[:, :3, 3]) <= reach
    out[~near & skin.inside(X[:, :3, 3])] = -behind  # the whole brush inside a closed skin
    idx = np.flatnonzero(near)
    P_T = np.column_stack([grid.xy, np.full(g, -behind)]).astype(np.float32)
    per = max(1, chunk // g)
    for a in range(0, len(idx), per):
        Xc = X[idx[a : a + per]].astype(np.float32)
        rays = np.empty((len(Xc), g, 6), np.float32)
        rays[..., :3] = P_T @ Xc[:, :3, :3].transpose(0, 2, 1)
        rays[..., :3] += (Xc[:, :3, 3] - skin.shift.astype(np.float32))[:, None, :]
        rays[..., 3:] = Xc[:, None, :3, 2]
        t, back = skin.cast_shifted(rays.reshape(-1, 6))
        gap = t - behind
        gap[back] = -behind
        gap[~np.isfinite(t) | (gap > ahead)] = np.inf
        out[idx[a : a + per]] = gap.reshape(len(Xc), g)
    return out


@dataclass
class BrushContact:
    """The brush model's answer for N tool poses (see :func:`brush_contact`).

    ``X_BT`` (N,4,4) the poses in {B}; ``gap`` (N,G) m the skin along each bristle line
    (:func:`gap_field`); ``grid`` the bristles; ``stiffness`` (N/m^3); ``limit`` (m) the
    largest allowed compression; ``behind`` (m) how deep the rays looked behind the face,
    ``ahead`` (m) how far in front (the moves :meth:`offset_for_force` can answer)."""

    X_BT: np.ndarray
    gap: np.ndarray
    grid: BristleGrid
    stiffness: float
    limit: float
    behind: float
    ahead: float = 0.02

    @property
    def compression(self) -> np.ndarray:
        """(N,G) m: how far each bristle is pushed back (0 where it does not touch)."""
        return np.clip(-self.gap, 0.0, None)

    @property
    def touching(self) -> np.ndarray:
        """(N,G) bool: the bristle meets the skin (compression > 0)."""
        return self.gap < 0.0

    @property
    def in_contact(self) -> np.ndarray:
        """(N,) bool: any bristle (rim included) touches the skin."""
        return np.any(self.touching, axis=1)

    @property
    def force(self) -> np.ndarray:
        """(N,) N: the normal force of the brush on the skin along +z_T (>= 0)."""
        return self.compression @ (self.stiffness * self.grid.area)

    @property
    def max_compression(self) -> np.ndarray:
        """(N,) m: the deepest point of the brush face inside the skin (0: no contact)."""
        return np.max(self.compression, axis=1)

    @property
    def over_limit(self) -> np.ndarray:
        """(N,) bool: some bristle is compressed beyond ``limit``."""
        return self.max_compression > self.limit

    def _bristle_forces(self) -> np.ndarray:
        return self.compression * (self.stiffness * self.grid.area)

    @property
    def centre_T(self) -> np.ndarray:
        """(N,3) m: the centre of pressure on the face, in {T} (z = 0; NaN without force)."""
        f = self._bristle_forces()
        F = f.sum(axis=1)
        with np.errstate(invalid="ignore", divide="ignore"):
            xy = (f @ self.grid.xy) / F[:, None]
        xy[~(F > 0)] = np.nan
        return np.column_stack([xy, np.where(F > 0, 0.0, np.nan)])

    @property
    def torque_T(self) -> np.ndarray:
        """(N,3) N*m: the torque of the skin's push on the brush about the TCP, in {T}: each
        bristle at (x, y, 0) is pushed with (0, 0, -f), so tau = (-sum y f, sum x f, 0)."""
        f = self._bristle_forces()
        tx = -(f @ self.grid.xy[:, 1])
        ty = f @ self.grid.xy[:, 0]
        return np.column_stack([tx, ty, np.zeros(len(f))])

    def patch_points_B(self, i: int | None = None) -> tuple[np.ndarray, np.ndarray]:
        """The contact patch on the skin in {B}: the skin point of every touching bristle
        (M,3) m and the index of its sample (M,); ``i`` restricts to sample ``i``."""
        rows = np.arange(len(self.gap)) if i is None else np.array([int(i)])
        T = self.touching[rows]
        s, b = np.nonzero(T)
        X = self.X_BT[rows[s]]
        g = np.clip(self.gap[rows[s], b], -self.behind, None)
        p_T = np.column_stack([self.grid.xy[b], g])
        p_B = np.einsum("nij,nj->ni", X[:, :3, :3], p_T) + X[:, :3, 3]
        return p_B, rows[s]

    def force_at_offset(self, d: np.ndarray) -> np.ndarray:
        """(N,) N: the force if each pose moved ``d`` (N,) m further along its +z_T (the
        bristle lines do not change, so the gaps just shift by ``-d``)."""
        d = np.asarray(d, dtype=float).reshape(-1, 1)
        c = np.clip(d - self.gap, 0.0, None)
        return c @ (self.stiffness * self.grid.area)

    def offset_for_force(self, F: float | np.ndarray) -> np.ndarray:
        """(N,) m: the move along +z_T that gives the force ``F`` (N), exactly (the force is
        piecewise linear in the move); NaN where no skin lies within the look-ahead or the
        move would go beyond it (skin farther ahead than ``ahead`` is not seen)."""
        d = offset_for_force(self.gap, self.stiffness * self.grid.area, F)
        return np.where(d <= self.ahead, d, np.nan)

    def offset_for_compression(self, c: float) -> np.ndarray:
        """(N,) m: the move along +z_T that compresses the deepest bristle by ``c`` m
        (a tilted brush placed by its deepest bristle); NaN without skin ahead."""
        d = c + np.min(self.gap, axis=1)
        return np.where(np.isfinite(d) & (d <= self.ahead), d, np.nan)


def offset_for_force(gap: np.ndarray, w: np.ndarray, F: float | np.ndarray) -> np.ndarray:
    """Solve ``sum_i w_i max(0, d - gap_i) = F`` for ``d`` per row of ``gap`` (N,G) m with
    weights ``w`` (G,) N/m; ``F`` (N) scalar or (N,). NaN where the row has no finite gap
    with weight > 0."""
    gap = np.asarray(gap, dtype=float)
    n = len(gap)
    Fv = np.broadcast_to(np.asarray(F, dtype=float), (n,))
    wv = np.broadcast_to(np.asarray(w, dtype=float), gap.shape)
    ok = np.isfinite(gap) & (wv > 0)
    s = np.where(ok, gap, np.inf)
    order = np.argsort(s, axis=1)
    s = np.take_along_axis(s, order, axis=1)
    ws = np.take_along_axis(np.where(ok, wv, 0.0), order, axis=1)
    W = np.cumsum(ws, axis=1)
    S = np.cumsum(ws * np.where(np.isfinite(s), s, 0.0), axis=1)
    nxt = np.concatenate([s[:, 1:], np.full((n, 1), np.inf)], axis=1)
    with np.errstate(invalid="ignore"):
        F_next = W * nxt - S  # force when d reaches the next gap
    reach = F_next >= Fv[:, None]
    reach &= W > 0
    j = np.argmax(reach, axis=1)
    found = reach[np.arange(n), j]
    Wj, Sj = W[np.arange(n), j], S[np.arange(n), j]
    with np.errstate(invalid="ignore", divide="ignore"):
        d = (Fv + Sj) / Wj
    return np.where(found, d, np.nan)


def brush_contact(
    X_BT: np.ndarray,
    skin: SkinMesh,
    tool: ToolConfig | None = None,
    grid: BristleGrid | None = None,
    pitch: float = DEFAULT_PITCH,
    ahead: float = 0.02,
) -> BrushContact:
    """The brush model at tool poses ``X_BT`` (N,4,4) or (4,4) in {B} against ``skin``.

    ``tool`` gives the brush (radius, bristle length, stiffness, deflection limit; default
    ``ToolConfig()``); ``grid`` the bristles (default :func:`bristle_grid` at ``pitch`` m);
    ``ahead`` (m): how far in front of the face the skin is looked for (the gaps the
    planner can close). Returns the compression field, patch, force, centre and torque as
    a :class:`BrushContact`."""
    tool = tool or ToolConfig()
    if grid is None:
        grid = bristle_grid(tool.brush_radius, pitch)
    elif abs(grid.radius - tool.brush_radius) > 1e-12:
        raise ContactModelError(
            f"grid radius {grid.radius} m differs from ToolConfig.brush_radius "
            f"{tool.brush_radius} m"
        )
    X = _check_poses(X_BT)
    gap = gap_field(X, skin, grid, tool.brush_length, ahead)
    return BrushContact(
        X, gap, grid, tool.bristle_stiffness, tool.bristle_max_deflection, tool.brush_length, ahead
    )
