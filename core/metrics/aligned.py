"""Inputs of one evaluation on the common time grid, cleaned once.

Phantom steps that are not finite (a trace that left the road network) are moved far away
so that every bound prunes them, and flagged in `step_ok`. Trajectory rows with non-finite
state are zeroed for the arithmetic and flagged in `ego_ok`.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ..types import AgentType, EgoParams, PhantomPredictions, TrajectoryBatch, car_mass

FAR = 1.0e9  # position of ignored phantom steps (m); any distance bound rejects it

# Masses (kg) of the harm model; None = car formula on the nominal footprint. Motorcycles
# are not listed in the reference figures: 250 kg, the value of the harm model's authors.
_MASS = {
    AgentType.PEDESTRIAN: 75.0,
    AgentType.BICYCLE: 90.0,
    AgentType.CAR: None,
    AgentType.TRUCK: 25000.0,
    AgentType.BUS: 13000.0,
    AgentType.MOTORCYCLE: 250.0,
    AgentType.STATIC: None,
}


_UNPROTECTED = np.array([int(k) for k in AgentType if k.unprotected])


def obstacle_mass(kind: np.ndarray, length: np.ndarray, width: np.ndarray) -> np.ndarray:
    """(P,) mass in kg per AgentType code; cars and static obstacles use the car formula."""
    kind = np.asarray(kind)
    out = np.asarray(car_mass(length, width), dtype=np.float64).copy()
    for k, m in _MASS.items():
        if m is not None:
            out[kind == int(k)] = m
    return out


def unprotected(kind: np.ndarray) -> np.ndarray:
    """(P,) True for vulnerable road users."""
    return np.isin(np.asarray(kind), _UNPROTECTED)


def common_steps(trajs: TrajectoryBatch, preds: PhantomPredictions) -> int:
    """Number of leading steps both time grids share; ValueError if they differ."""
    te, tp = trajs.t, preds.t
    if te.shape[0] == 0:
        raise ValueError("trajectories have an empty time grid")
    if preds.n == 0:
        return te.shape[0]
    if tp.shape[0] == 0:
        raise ValueError("predictions have an empty time grid")
    scale = max(1.0, float(np.max(np.abs(te))))
    tol = 1e-6 * scale
    if abs(te[0] - tp[0]) > tol:
        raise ValueError(
            f"time grids differ: trajectories start at t={te[0]:g} s, predictions at t={tp[0]:g} s"
        )
    if te.shape[0] > 1 and tp.shape[0] > 1:
        dte, dtp = te[1] - te[0], tp[1] - tp[0]
        if abs(dte - dtp) > tol:
            raise ValueError(
                f"time grids differ: trajectories have dt={dte:g} s, predictions dt={dtp:g} s; "
                "resample one of them"
            )
    steps = min(te.shape[0], tp.shape[0])
    if not np.max(np.abs(te[:steps] - tp[:steps])) <= tol:  # np.allclose: 10x the overhead
        raise ValueError("time grids differ: the common steps are not at the same times")
    return steps


def _finite_rows(arrays: list[np.ndarray]) -> np.ndarray:
    """(N,) True where every (N, T) array is finite along the whole row."""
    ok = np.isfinite(arrays[0]).all(axis=1)
    for a in arrays[1:]:
        ok &= np.isfinite(a).all(axis=1)
    return ok


@dataclass(frozen=True)
class Aligned:
    """Cleaned arrays on the common grid. Ego (N, T), phantoms (P, T) or (P,)."""

    t: np.ndarray  # (T,) s from t[0]
    ego: EgoParams
    ex: np.ndarray
    ey: np.ndarray
    eh: np.ndarray
    ev: np.ndarray
    ec: np.ndarray  # cos heading
    es: np.ndarray  # sin heading
    ego_ok: np.ndarray  # (N,)
    px: np.ndarray
    py: np.ndarray
    ph: np.ndarray
    pv: np.ndarray
    pc: np.ndarray
    ps: np.ndarray
    cov: np.ndarray  # (P, T, 2, 2), zero at ignored steps
    pl: np.ndarray  # (P,) nominal length
    pw: np.ndarray  # (P,) nominal width
    ql: np.ndarray  # (P, T) occupancy length, >= nominal
    qw: np.ndarray  # (P, T) occupancy width, >= nominal
    kind: np.ndarray  # (P,)
    step_ok: np.ndarray  # (P, T)
    defined: np.ndarray  # (N,) every metric of the row is defined

    @property
    def n(self) -> int:
        return self.ex.shape[0]

    @property
    def p(self) -> int:
        return self.px.shape[0]

    @property
    def steps(self) -> int:
        return self.t.shape[0]

    @staticmethod
    def build(trajs: TrajectoryBatch, preds: PhantomPredictions, ego: EgoParams) -> Aligned:
        steps = common_steps(trajs, preds)
        t = trajs.t[:steps] - trajs.t[0]
        e = [np.asarray(getattr(trajs, f)[:, :steps]) for f in ("x", "y", "heading", "v")]
        ego_ok = _finite_rows(e)
        if ego_ok.all():  # the usual case: no cleaning; writable copies, as the kernels
            # are compiled for writable arrays (numba types read-only ones apart)
            ex, ey, eh, ev = (np.array(a, dtype=np.float64, order="C") for a in e)
        else:
            ex, ey, eh, ev = (np.where(ego_ok[:, None], a, 0.0) for a in e)

        p = preds.n
        raw = [
            np.asarray(getattr(preds, f)[:, :steps])
            for f in ("x", "y", "heading", "v", "occ_length", "occ_width")
        ]
        cov = np.asarray(preds.cov[:, :steps])
        step_ok = np.isfinite(cov).all(axis=(2, 3))
        for a in raw:
            step_ok &= np.isfinite(a)
        pxr, pyr, phr, pvr, qlr, qwr = raw
        px = np.where(step_ok, pxr, FAR)
        py = np.where(step_ok, pyr, FAR)
        ph = np.where(step_ok, phr, 0.0)
        pv = np.where(step_ok, pvr, 0.0)
        pl = np.asarray(preds.length, dtype=np.float64)
        pw = np.asarray(preds.width, dtype=np.float64)
        ql = np.maximum(np.where(step_ok, qlr, 0.0), pl[:, None])
        qw = np.maximum(np.where(step_ok, qwr, 0.0), pw[:, None])
        cov = np.where(step_ok[:, :, None, None], cov, 0.0)

        if p == 0:
            defined = np.ones(trajs.n, bool)
        else:
            defined = ego_ok & bool(np.all(step_ok.any(axis=1)))
        return Aligned(
            t=t,
            ego=ego,
            ex=ex,
            ey=ey,
            eh=eh,
            ev=ev,
            ec=np.cos(eh),
            es=np.sin(eh),
            ego_ok=ego_ok,
            px=px,
            py=py,
            ph=ph,
            pv=pv,
            pc=np.cos(ph),
            ps=np.sin(ph),
            cov=cov,
            pl=pl,
            pw=pw,
            ql=ql,
            qw=qw,
            kind=np.asarray(preds.kind),
            step_ok=step_ok,
            defined=defined,
        )
