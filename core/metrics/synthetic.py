"""A realistic synthetic evaluation case, for benchmarks and smoke tests."""

from __future__ import annotations

import numpy as np

from ..types import AgentType, EgoParams, PhantomPredictions, TrajectoryBatch

# (kind, x, y, heading, speed, length, width): phantoms around a straight road along +x,
# placed so that many candidate trajectories pass close to them.
_TEMPLATES = (
    (AgentType.PEDESTRIAN, 14.0, -4.0, np.pi / 2, 1.4, 0.3, 0.5),  # crosses from the right
    (AgentType.BICYCLE, 19.0, 6.0, -np.pi / 2, 4.0, 2.0, 0.9),  # crosses from the left
    (AgentType.CAR, 38.0, 3.0, np.pi, 10.0, 4.8, 2.0),  # oncoming in the left lane
    (AgentType.PEDESTRIAN, 9.0, 3.2, -np.pi / 2, 1.4, 0.3, 0.5),  # steps out on the left
)


def synthetic_case(
    n: int = 1000, t: int = 30, p: int = 4, seed: int = 0, dt: float = 0.1
) -> tuple[TrajectoryBatch, PhantomPredictions, EgoParams]:
    """An ego fan of n trajectories (t steps of dt) on a straight road at 8 m/s and p
    phantom predictions crossing or approaching its path.

    Trajectories combine a lateral offset of -3.5..3.5 m reached smoothly over the horizon
    with a constant acceleration of -4..+1.5 m/s^2. Phantoms move at constant velocity with
    a geometrically growing, along-track-elongated covariance and an occupancy footprint
    inflated from x1.2/x1.3 to x1.4/x2.5 over the horizon (the "ramp" model of
    PhantomConfig, on the factors of the paper's reference implementation).
    """
    rng = np.random.default_rng(seed)
    ego = EgoParams()
    time = np.arange(t) * dt
    horizon = max(time[-1], dt)

    d_end = rng.uniform(-3.5, 3.5, n)
    acc = rng.uniform(-4.0, 1.5, n)
    v0 = 8.0
    t_stop = np.where(acc < 0, -v0 / np.minimum(acc, -1e-9), np.inf)
    tt = np.minimum(time[None, :], t_stop[:, None])
    x = v0 * tt + 0.5 * acc[:, None] * tt * tt
    v = np.maximum(v0 + acc[:, None] * time[None, :], 0.0)
    tau = time / horizon
    blend = 10 * tau**3 - 15 * tau**4 + 6 * tau**5
    dblend = (30 * tau**2 - 60 * tau**3 + 30 * tau**4) / horizon
    y = d_end[:, None] * blend[None, :]
    vy = d_end[:, None] * dblend[None, :]
    heading = np.arctan2(vy, np.maximum(v, 1e-3))
    speed = np.hypot(v, vy)
    trajs = TrajectoryBatch(
        t=time, x=x, y=y, heading=heading, v=speed, a=np.broadcast_to(acc[:, None], x.shape)
    )

    rows = [_TEMPLATES[i % len(_TEMPLATES)] for i in range(p)]
    kind = np.array([int(r[0]) for r in rows], dtype=int)
    x0 = np.array([r[1] for r in rows]) + rng.normal(0.0, 0.5, p) * (np.arange(p) >= 4)
    y0 = np.array([r[2] for r in rows])
    hd = np.array([r[3] for r in rows])
    sp = np.array([r[4] for r in rows])
    length = np.array([r[5] for r in rows])
    width = np.array([r[6] for r in rows])
    px = x0[:, None] + sp[:, None] * np.cos(hd)[:, None] * time[None, :]
    py = y0[:, None] + sp[:, None] * np.sin(hd)[:, None] * time[None, :]
    ph = np.broadcast_to(hd[:, None], px.shape)
    pv = np.broadcast_to(sp[:, None], px.shape)
    grow = 1.05 ** np.arange(t)
    s_long = 0.3 * np.sqrt(grow)
    s_lat = 0.2 * np.sqrt(grow)
    c, s = np.cos(hd)[:, None], np.sin(hd)[:, None]
    cov = np.empty((p, t, 2, 2))
    cov[..., 0, 0] = (c * s_long) ** 2 + (s * s_lat) ** 2
    cov[..., 1, 1] = (s * s_long) ** 2 + (c * s_lat) ** 2
    cov[..., 0, 1] = cov[..., 1, 0] = c * s * (s_long**2 - s_lat**2)
    occ_l = length[:, None] * (1.2 + 0.2 * tau[None, :])
    occ_w = width[:, None] * (1.3 + 1.2 * tau[None, :])
    preds = PhantomPredictions(
        t=time,
        agent=np.arange(p),
        spawn=np.arange(p),
        kind=kind,
        length=length,
        width=width,
        x=px,
        y=py,
        heading=ph,
        v=pv,
        cov=cov,
        occ_length=occ_l,
        occ_width=occ_w,
    )
    return trajs, preds, ego
