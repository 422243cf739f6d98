"""The phantoms layer: phantom footprints at the planning instant, their predicted routes
and 2-sigma uncertainty ellipses at a few steps along the horizon."""

from __future__ import annotations

import numpy as np

from occluscope.core.types import PhantomPredictions

from .drawables import PHANTOM, Boxes, Drawable, Ellipses, Lines

Z_PHANTOM = 0.12
ELLIPSE_STEPS = 4  # ellipses at this many evenly spaced steps (the last one included)
SIGMAS = 2.0


def nan_split(x: np.ndarray, y: np.ndarray) -> list[np.ndarray]:
    """Runs of finite points of one polyline as (K, 2) arrays with K >= 2."""
    ok = np.isfinite(x) & np.isfinite(y)
    out = []
    if not ok.any():
        return out
    idx = np.flatnonzero(ok)
    breaks = np.flatnonzero(np.diff(idx) > 1)
    for run in np.split(idx, breaks + 1):
        if run.size >= 2:
            out.append(np.column_stack([x[run], y[run]]))
    return out


def ellipse_steps(T: int, k: int = ELLIPSE_STEPS) -> np.ndarray:
    """k step indices spread over a horizon of T steps, ending at the last one."""
    if T <= 1:
        return np.zeros(min(T, 1), dtype=int)
    return np.unique(np.linspace(0, T - 1, k + 1)[1:].round().astype(int))


def sigma_ellipses(cov: np.ndarray, sigmas: float = SIGMAS) -> tuple[np.ndarray, np.ndarray]:
    """Half axes (N, 2) (major first) and angle (N,) of the n-sigma ellipses of (N, 2, 2)
    covariances, from their eigen-decomposition."""
    cov = np.asarray(cov, dtype=float).reshape(-1, 2, 2)
    cov = 0.5 * (cov + np.swapaxes(cov, 1, 2))
    w, v = np.linalg.eigh(cov)  # ascending eigenvalues
    w = np.clip(w, 0.0, None)
    half = sigmas * np.sqrt(w[:, ::-1])
    major = v[:, :, 1]
    angle = np.arctan2(major[:, 1], major[:, 0])
    return half, angle


def phantom_drawables(pred: PhantomPredictions) -> list[Drawable]:
    P, T = pred.x.shape
    # Footprints at t0: one per agent (its route traces start at the same pose).
    _, first = np.unique(pred.agent, return_index=True)
    first = np.sort(first)
    x0, y0, h0 = pred.x[first, 0], pred.y[first, 0], pred.heading[first, 0]
    ok = np.isfinite(x0) & np.isfinite(y0) & np.isfinite(h0)
    first = first[ok]
    boxes = Boxes(
        "phantoms/footprints",
        np.column_stack([pred.x[first, 0], pred.y[first, 0]]).reshape(-1, 2),
        pred.heading[first, 0],
        pred.length[first],
        pred.width[first],
        PHANTOM,
        opacity=0.9,
        z=Z_PHANTOM,
        height=0.2,
    )
    strips: list[np.ndarray] = []
    for i in range(P):
        strips.extend(nan_split(pred.x[i], pred.y[i]))
    routes = Lines("phantoms/routes", tuple(strips), PHANTOM, width=1.5, z=Z_PHANTOM)
    # Uncertainty ellipses growing along the horizon.
    ks = ellipse_steps(T)
    if P and ks.size:
        cx = pred.x[:, ks].reshape(-1)
        cy = pred.y[:, ks].reshape(-1)
        cov = pred.cov[:, ks].reshape(-1, 2, 2)
        good = np.isfinite(cx) & np.isfinite(cy) & np.all(np.isfinite(cov), axis=(1, 2))
        half, angle = sigma_ellipses(cov[good])
        xy = np.column_stack([cx[good], cy[good]])
    else:
        half, angle, xy = np.zeros((0, 2)), np.zeros(0), np.zeros((0, 2))
    ell = Ellipses(
        "phantoms/uncertainty", xy, half, angle, PHANTOM, opacity=0.25, z=Z_PHANTOM - 0.01
    )
    return [boxes, routes, ell]
