"""The face frame {F}: the canonical face model fitted to the 3D landmarks.

A similarity fit (Umeyama: scale s, rotation R_BF, translation p_BF) maps the canonical model's
vertices (metres, x to the person's left, y up, z out of the face) onto the located landmarks in
{B}: ``p_B = s R_BF p_F + p_BF``. It gives the face's frontal axis (R_BF[:, 2]), its lateral axis
(R_BF[:, 0], to the person's left) and stand-ins for landmarks that could not be located.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from facewash.regions.topology import load_canonical_face

__all__ = ["LandmarkError", "FaceFrame", "fit_face_frame", "fill_missing_landmarks"]


class LandmarkError(ValueError):
    """The landmarks (``Reconstruction.landmarks_B``) are missing, malformed or too few."""


@dataclass(frozen=True)
class FaceFrame:
    """Similarity pose of the canonical face in {B}: ``p_B = scale * R_BF @ p_F + p_BF``;
    ``rms_m`` the fit's RMS residual (m) over the ``n_used`` landmarks used."""

    scale: float
    R_BF: np.ndarray
    p_BF: np.ndarray
    rms_m: float
    n_used: int

    def to_base(self, p_F: np.ndarray) -> np.ndarray:
        """Canonical-model points (N, 3) in metres -> {B}."""
        return self.scale * np.asarray(p_F, float) @ self.R_BF.T + self.p_BF

    def to_face(self, p_B: np.ndarray) -> np.ndarray:
        """{B} points (N, 3) -> canonical-model coordinates (m, unscaled by ``scale``)."""
        return (np.asarray(p_B, float) - self.p_BF) @ self.R_BF / self.scale


def fit_face_frame(landmarks_B: np.ndarray, min_landmarks: int = 120) -> FaceFrame:
    """Fit the canonical model to the located landmarks (468, 3) in {B} (NaN rows = missing).

    Raises :class:`LandmarkError` when the array has the wrong shape or fewer than
    ``min_landmarks`` rows are finite."""
    L = np.asarray(landmarks_B, dtype=float)
    if L.shape != (468, 3):
        raise LandmarkError(f"Reconstruction.landmarks_B: expected shape (468, 3), got {L.shape}")
    ok = np.all(np.isfinite(L), axis=1)
    if ok.sum() < min_landmarks:
        raise LandmarkError(
            f"Reconstruction.landmarks_B: only {int(ok.sum())} of 468 landmarks located "
            f"(need at least {min_landmarks}) - cannot place the face regions"
        )
    V, _ = load_canonical_face()
    src, dst = V[ok], L[ok]
    ms, md = src.mean(0), dst.mean(0)
    A, B = src - ms, dst - md
    U, S, Wt = np.linalg.svd(B.T @ A / len(A))
    D = np.eye(3)
    if np.linalg.det(U @ Wt) < 0:
        D[2, 2] = -1
    R = U @ D @ Wt
    var = (A**2).sum() / len(A)
    s = float(np.trace(np.diag(S) @ D) / var)
    p = md - s * R @ ms
    res = dst - (s * src @ R.T + p)
    return FaceFrame(s, R, p, float(np.sqrt((res**2).sum(1).mean())), int(ok.sum()))


def fill_missing_landmarks(landmarks_B: np.ndarray, frame: FaceFrame) -> np.ndarray:
    """Copy of the landmarks with NaN rows replaced by the fitted canonical model's vertices."""
    L = np.array(landmarks_B, dtype=float)
    bad = ~np.all(np.isfinite(L), axis=1)
    if bad.any():
        V, _ = load_canonical_face()
        L[bad] = frame.to_base(V[bad])
    return L
