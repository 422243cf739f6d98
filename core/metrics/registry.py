"""Metric registry, shared intermediates and the `evaluate` entry point.

Every metric is a function of an evaluation `Context` that returns, per trajectory, its
value and the index of the prediction that produced it. A metric declares the shared
intermediates it needs ("pairs", "contact", "cp", ...); the context computes each
intermediate at most once per evaluation and only when some requested metric needs it.

Conventions (the same for every metric):

* All metrics aggregate over the phantom predictions by their worst case.
* No conflict: inf for times and distances (ttc, wttc, ttce, dce), 0 for cp, harm, risk,
  btn; worst index -1. With zero predictions every value is "no conflict" and defined.
  dce and ttce describe the closest encounter, which always exists once a prediction has a
  step: they are inf only without predictions.
* Undefined (NaN value, worst -1, defined False): every value of a trajectory whose x, y,
  heading or v is not finite on the common steps, and every value of every trajectory if
  some prediction has no finite step (its contribution to the worst case is unknown).
  Non-finite steps of a prediction (any of x, y, heading, v, occupancy size or covariance
  not finite, e.g. a trace that left the road network) are otherwise ignored.
* Time grids: trajectories and predictions must share dt and start; the common prefix of
  steps is used. Times are reported in s from t[0].
"""

from __future__ import annotations

import math
from collections.abc import Callable, Sequence
from dataclasses import dataclass

import numpy as np

from ..types import EgoParams, PhantomPredictions, TrajectoryBatch
from . import _jit, kernels
from .aligned import Aligned, obstacle_mass, unprotected
from .brake import required_deceleration
from .gauss import CLIP, rect_probability
from .geometry import circumradius, inradius, rect_distance, rect_overlap
from .table import MetricConfig, MetricTable


@dataclass(frozen=True)
class Intermediate:
    """A shared partial result: name, the intermediates it needs, and how to compute it."""

    name: str
    requires: tuple[str, ...]
    compute: Callable[[Context], object]


@dataclass(frozen=True)
class Metric:
    """One registered metric and everything the rest of the project needs to know about it.

    worse: "higher" if larger values are more critical (cp, harm, risk, btn: a limit on
    it is a maximum), "lower" for times and distances (a limit is a minimum). unit: "s",
    "m" or "" (dimensionless). no_conflict: the value reported when nothing conflicts.
    probability: values lie in 0..1 (a limit above 1 is meaningless). limit_range: the
    sensible range of a limit (lo, hi), limit_step: its resolution, typical_limit: a
    starting value for a limit control, log_scale: limits are best chosen on a log scale
    (their useful range spans decades).
    """

    name: str
    unit: str
    worse: str
    no_conflict: float
    requires: tuple[str, ...]
    compute: Callable[[Context], tuple[np.ndarray, np.ndarray]]
    doc: str = ""
    probability: bool = False
    limit_range: tuple[float, float] = (0.0, 1.0)
    limit_step: float = 0.01
    typical_limit: float = 0.0
    log_scale: bool = False

    def __post_init__(self) -> None:
        if self.worse not in ("higher", "lower"):
            raise ValueError(f"metric {self.name}: worse must be 'higher' or 'lower'")
        lo, hi = self.limit_range
        if not (0.0 <= lo < hi and math.isfinite(hi)):
            raise ValueError(f"metric {self.name}: limit_range must be 0 <= lo < hi < inf")
        if not (lo <= self.typical_limit <= hi) or not self.limit_step > 0:
            raise ValueError(f"metric {self.name}: typical_limit or limit_step out of range")

    @property
    def is_maximum(self) -> bool:
        """A limit on this metric is a maximum (value <= limit passes)."""
        return self.worse == "higher"

    @property
    def limit_kind(self) -> str:
        """ "max" or "min": how a limit on this metric reads."""
        return "max" if self.is_maximum else "min"

    @property
    def summary(self) -> str:
        """The first sentence of the docstring."""
        first = " ".join(self.doc.split())
        return first.split(". ")[0].rstrip(".") if first else ""


DEFAULT_CONFIG = MetricConfig()  # frozen, so sharing the default is safe
INTERMEDIATES: dict[str, Intermediate] = {}
METRICS: dict[str, Metric] = {}


def intermediate(name: str, requires: tuple[str, ...] = ()):
    def deco(fn):
        if name in INTERMEDIATES:
            raise ValueError(f"intermediate {name!r} is registered twice")
        INTERMEDIATES[name] = Intermediate(name, requires, fn)
        return fn

    return deco


def metric(
    name: str,
    *,
    unit: str,
    worse: str,
    no_conflict: float,
    requires: tuple[str, ...],
    probability: bool = False,
    limit_range: tuple[float, float] = (0.0, 1.0),
    limit_step: float = 0.01,
    typical_limit: float = 0.0,
    log_scale: bool = False,
):
    """Register a metric function `fn(ctx) -> (values (N,), worst (N,))` with what it is
    (see `Metric`); a name registered twice raises ValueError."""

    def deco(fn):
        if name in METRICS:
            raise ValueError(f"metric {name!r} is registered twice")
        METRICS[name] = Metric(
            name,
            unit,
            worse,
            no_conflict,
            requires,
            fn,
            (fn.__doc__ or "").strip(),
            probability=probability,
            limit_range=limit_range,
            limit_step=limit_step,
            typical_limit=typical_limit,
            log_scale=log_scale,
        )
        return fn

    return deco


def metric_names() -> tuple[str, ...]:
    """Names of all registered metrics, in registration order."""
    return tuple(METRICS)


class Context:
    """Inputs of one evaluation plus a lazy cache of the shared intermediates."""

    def __init__(self, aligned: Aligned, config: MetricConfig = DEFAULT_CONFIG) -> None:
        self.al = aligned
        self.config = config
        self._cache: dict[str, object] = {}
        self.computed: list[str] = []  # intermediates in the order they were computed

    def get(self, name: str):
        if name not in self._cache:
            spec = INTERMEDIATES[name]
            for dep in spec.requires:
                self.get(dep)
            self._cache[name] = spec.compute(self)
            self.computed.append(name)
        return self._cache[name]

    def has(self, name: str) -> bool:
        return name in self._cache


# --------------------------------------------------------------------------- helpers


def _decode(flat: np.ndarray, p: int, steps: int):
    n, rem = np.divmod(flat, p * steps)
    pi, t = np.divmod(rem, steps)
    return n, pi, t


def _first_true(mask: np.ndarray) -> np.ndarray:
    """Index of the first True along the last axis, or the axis length if none."""
    steps = mask.shape[-1]
    return np.where(mask.any(axis=-1), mask.argmax(axis=-1), steps)


def _ego_half(al: Aligned) -> tuple[float, float]:
    return 0.5 * al.ego.length, 0.5 * al.ego.width


def _worst_max(v: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """(N, P, ...) -> largest value per row and the prediction index behind it (-1 if 0)."""
    n, p = v.shape[:2]
    flat = v.reshape(n, -1)
    j = flat.argmax(axis=1)
    val = flat[np.arange(n), j]
    worst = np.where(val > 0.0, j // (flat.shape[1] // p), -1)
    return val, worst


# ---------------------------------------------------------------------- intermediates


@dataclass(frozen=True)
class Pairs:
    """Centre offsets phantom - ego (N, P, T) in the map frame and squared distances."""

    dx: np.ndarray
    dy: np.ndarray
    d2: np.ndarray


@intermediate("pairs")
def _pairs(ctx: Context) -> Pairs:
    al = ctx.al
    dx = al.px[None] - al.ex[:, None]
    dy = al.py[None] - al.ey[:, None]
    return Pairs(dx, dy, dx * dx + dy * dy)


@dataclass(frozen=True)
class Contact:
    """Footprint contact (N, P, T) and the first contact step (N, P) (T if none)."""

    mask: np.ndarray
    first: np.ndarray


def _contact_mask(ctx: Context, pa: np.ndarray, pb: np.ndarray, known: Contact | None) -> Contact:
    """Contact of the ego with phantom rectangles of half-sides pa, pb (P, T), or'ed with
    a known contact (which it must imply): the kernel, or its numpy twin."""
    al = ctx.al
    pa, pb = np.ascontiguousarray(pa), np.ascontiguousarray(pb)
    if not _jit.enabled():
        mask = contact_numpy(ctx, pa, pb, None if known is None else known.mask)
        return Contact(mask, _first_true(mask))
    a, b = _ego_half(al)
    mask, first = kernels.contact_kernel(
        al.ex, al.ey, al.ec, al.es, a, b, al.px, al.py, al.pc, al.ps, pa, pb,
        kernels._NO_KNOWN if known is None else known.mask, known is not None,
    )  # fmt: skip
    return Contact(mask, first)


def contact_numpy(ctx: Context, pa: np.ndarray, pb: np.ndarray, known: np.ndarray | None):
    """Twin of kernels.contact_kernel: bounding discs decide most pairs, the
    separating-axis test the rest."""
    al = ctx.al
    pr: Pairs = ctx.get("pairs")
    a, b = _ego_half(al)
    near = ((circumradius(a, b) + circumradius(pa, pb)) ** 2)[None]
    sure = ((inradius(a, b) + inradius(pa, pb)) ** 2)[None]
    mask = pr.d2 <= sure
    if known is not None:
        mask |= known
    idx = np.flatnonzero((pr.d2 <= near) & ~mask)
    if idx.size:
        mask.ravel()[idx] = _rect_pairs(ctx, idx, rect_overlap, pa, pb)
    return mask


def _rect_pairs(ctx: Context, idx: np.ndarray, kernel, pa: np.ndarray, pb: np.ndarray):
    """A rectangle kernel of geometry.py (rect_overlap, rect_distance) at the flat
    (n, p, t) indices idx: ego poses against phantom rectangles of half-sides pa, pb
    (P, T)."""
    al = ctx.al
    pr: Pairs = ctx.get("pairs")
    steps = al.steps
    n, p, t = _decode(idx, al.p, steps)
    et = n * steps + t
    pt = p * steps + t
    a, b = _ego_half(al)
    return kernel(
        pr.dx.ravel()[idx],
        pr.dy.ravel()[idx],
        al.ec.ravel()[et],
        al.es.ravel()[et],
        a,
        b,
        al.pc.ravel()[pt],
        al.ps.ravel()[pt],
        pa.ravel()[pt],
        pb.ravel()[pt],
    )


@intermediate("contact")
def _contact(ctx: Context) -> Contact:
    al = ctx.al
    pa = np.repeat(0.5 * al.pl[:, None], al.steps, axis=1)
    pb = np.repeat(0.5 * al.pw[:, None], al.steps, axis=1)
    return _contact_mask(ctx, pa, pb, None)


@intermediate("occupancy_contact", requires=("contact",))
def _occupancy_contact(ctx: Context) -> Contact:
    al = ctx.al
    # the occupancy footprint contains the nominal one, so nominal contact implies it
    return _contact_mask(ctx, 0.5 * al.ql, 0.5 * al.qw, ctx.get("contact"))


@dataclass(frozen=True)
class Closest:
    """Closest encounter per trajectory: distance (N,), step index (N,), prediction (N,)."""

    distance: np.ndarray
    step: np.ndarray
    worst: np.ndarray


@intermediate("closest", requires=("contact",))
def _closest(ctx: Context) -> Closest:
    al = ctx.al
    con: Contact = ctx.get("contact")
    if not _jit.enabled():
        return closest_numpy(ctx, con)
    a, b = _ego_half(al)
    value, step, worst = kernels.closest_kernel(
        al.ex, al.ey, al.ec, al.es, a, b, al.px, al.py, al.pc, al.ps,
        0.5 * al.pl, 0.5 * al.pw, con.first,
    )  # fmt: skip
    return Closest(value, step, worst)


def closest_numpy(ctx: Context, con: Contact) -> Closest:
    """Twin of kernels.closest_kernel."""
    al = ctx.al
    n, p, steps = al.n, al.p, al.steps
    pr: Pairs = ctx.get("pairs")
    a, b = _ego_half(al)
    pa, pb = 0.5 * al.pl, 0.5 * al.pw

    # rows with contact: distance 0 first reached at the earliest contact
    first_step = con.first.min(axis=1)
    first_pred = con.first.argmin(axis=1)
    touching = first_step < steps

    # other rows: exact distance only where the lower bound (circumscribed discs) does not
    # exceed the row's best upper bound (inscribed discs)
    d = np.sqrt(pr.d2)
    upper = np.maximum(d - (inradius(a, b) + inradius(pa, pb))[None, :, None], 0.0)
    best_upper = upper.reshape(n, -1).min(axis=1)
    lower = d - (circumradius(a, b) + circumradius(pa, pb))[None, :, None]
    cand = (lower <= best_upper[:, None, None]) & ~touching[:, None, None]
    dist = np.full((n, p, steps), np.inf)
    idx = np.flatnonzero(cand)
    if idx.size:
        shape = (p, steps)
        dist.ravel()[idx] = _rect_pairs(
            ctx,
            idx,
            rect_distance,
            np.broadcast_to(pa[:, None], shape),
            np.broadcast_to(pb[:, None], shape),
        )
    # earliest step first, then lowest prediction index, among equal distances
    by_time = dist.transpose(0, 2, 1).reshape(n, steps * p)
    j = by_time.argmin(axis=1)
    value = by_time[np.arange(n), j]
    step = np.where(touching, first_step, j // p)
    worst = np.where(touching, first_pred, j % p)
    value = np.where(touching, 0.0, value)
    return Closest(value, step, worst)


@dataclass(frozen=True)
class CollisionProbability:
    """Per-step collision probability (N, P, T)."""

    cp: np.ndarray


def _phantom_size(ctx: Context) -> tuple[np.ndarray, np.ndarray]:
    """(P, T) length and width of the phantoms for cp and harm: the occupancy footprint,
    or the nominal one (MetricConfig.inflated_footprint)."""
    al = ctx.al
    if ctx.config.inflated_footprint:
        return al.ql, al.qw
    shape = (al.p, al.steps)
    return np.broadcast_to(al.pl[:, None], shape), np.broadcast_to(al.pw[:, None], shape)


@intermediate("cp")
def _cp(ctx: Context) -> CollisionProbability:
    al = ctx.al
    a, b = _ego_half(al)
    ln, wd = _phantom_size(ctx)
    r = np.sqrt(ln * wd / math.pi)  # (P, T) disc of the phantom's area
    ha, hb = a + r, b + r  # (P, T) half-sides of the inflated ego rectangle
    sxx = np.ascontiguousarray(al.cov[..., 0, 0])
    syy = np.ascontiguousarray(al.cov[..., 1, 1])
    sxy = np.ascontiguousarray(al.cov[..., 0, 1])
    lam = 0.5 * (sxx + syy) + np.sqrt(0.25 * (sxx - syy) ** 2 + sxy * sxy)
    # Gaussian mass beyond CLIP sigmas of the largest axis is negligible (< 1e-9)
    reach = circumradius(ha, hb) + CLIP * np.sqrt(lam)
    reach2 = reach * reach
    if not _jit.enabled():
        return CollisionProbability(cp_numpy(ctx, sxx, syy, sxy, ha, hb, reach2))
    cp = kernels.cp_kernel(
        al.ex, al.ey, al.ec, al.es, al.px, al.py, sxx, syy, sxy, ha, hb, reach2, al.step_ok
    )
    return CollisionProbability(cp)


def cp_numpy(ctx: Context, sxx, syy, sxy, ha, hb, reach2) -> np.ndarray:
    """Twin of kernels.cp_kernel: (N, P, T) cp of the pairs within reach at defined steps,
    by gauss.rect_probability (float64) on the flat pairs."""
    al = ctx.al
    n, p, steps = al.n, al.p, al.steps
    pr: Pairs = ctx.get("pairs")
    cp = np.zeros((n, p, steps))
    idx = np.flatnonzero((pr.d2 <= reach2[None]) & al.step_ok[None])
    if idx.size:
        ni, pi, ti = _decode(idx, p, steps)
        et = ni * steps + ti
        pt = pi * steps + ti
        c, s = al.ec.ravel()[et], al.es.ravel()[et]
        dx, dy = pr.dx.ravel()[idx], pr.dy.ravel()[idx]
        xx, yy, xy = sxx.ravel()[pt], syy.ravel()[pt], sxy.ravel()[pt]
        cs = c * s
        cp.ravel()[idx] = rect_probability(
            dx * c + dy * s,
            dy * c - dx * s,
            c * c * xx + 2.0 * cs * xy + s * s * yy,
            s * s * xx - 2.0 * cs * xy + c * c * yy,
            cs * (yy - xx) + (c * c - s * s) * xy,
            ha.ravel()[pt],
            hb.ravel()[pt],
        )
    return cp


def harm_at(
    al: Aligned, n: np.ndarray, p: np.ndarray, t: np.ndarray, inflated: bool = True
) -> np.ndarray:
    """MAIS3+ probability of the other party (0..1) for collisions of trajectory n with
    prediction p at step t (flat index arrays), from the harm model of Geisslinger et al.
    that the paper uses for its harm and risk metric. A phantom car's mass is that of its
    occupancy footprint at the step (inflated, as the paper's reference implementation), or
    of its nominal footprint (inflated False)."""
    steps = al.steps
    et = n * steps + t
    pt = p * steps + t
    ve, vo = al.ev.ravel()[et], al.pv.ravel()[pt]
    ec, es = al.ec.ravel()[et], al.es.ravel()[et]
    pc, ps = al.pc.ravel()[pt], al.ps.ravel()[pt]
    cos_pdof = -(ec * pc + es * ps)  # pdof = yaw_obs - yaw_ego + pi
    dv = np.sqrt(np.maximum(ve * ve + vo * vo + 2.0 * ve * vo * cos_pdof, 0.0))
    m_ego = al.ego.mass
    if inflated:
        m_obs = obstacle_mass(al.kind[p], al.ql.ravel()[pt], al.qw.ravel()[pt])
    else:
        m_obs = obstacle_mass(al.kind, al.pl, al.pw)[p]
    dv_obs = m_ego / (m_ego + m_obs) * dv
    # where the phantom is hit: the ego's position seen from the phantom's heading
    rx = al.ex.ravel()[et] - al.px.ravel()[pt]
    ry = al.ey.ravel()[et] - al.py.ravel()[pt]
    fx = rx * pc + ry * ps
    fy = np.abs(ry * pc - rx * ps)
    front = (fx > fy) | ((fx == 0.0) & (fy == 0.0))
    rear = -fx > fy
    area = np.where(front, 0.0, np.where(rear, -0.431, 0.244))
    protected = 1.0 / (1.0 + np.exp(-(-4.457 + 0.177 * dv_obs + area)))
    vulnerable = 1.0 / (1.0 + np.exp(3.164 - 0.288 * dv_obs))
    return np.where(unprotected(al.kind)[p], vulnerable, protected)


@dataclass(frozen=True)
class Harm:
    """harm: (N, P) harm at each prediction's step of highest cp (0 unless that cp >
    harm_min_cp). risk: (N, P, T) cp x harm per step."""

    harm: np.ndarray
    risk: np.ndarray


def _masses(ctx: Context) -> np.ndarray:
    """(P, T) masses of the phantoms in the harm model (see harm_at)."""
    al = ctx.al
    if ctx.config.inflated_footprint:
        kind = np.broadcast_to(al.kind[:, None], al.ql.shape)
        return obstacle_mass(kind, al.ql, al.qw)
    return np.repeat(obstacle_mass(al.kind, al.pl, al.pw)[:, None], al.steps, axis=1)


@intermediate("harm", requires=("cp",))
def _harm(ctx: Context) -> Harm:
    cp = ctx.get("cp").cp
    if not _jit.enabled():
        return harm_numpy(ctx, cp)
    al = ctx.al
    harm, risk = kernels.harm_kernel(
        cp, al.ex, al.ey, al.ev, al.ec, al.es, al.px, al.py, al.pv, al.pc, al.ps,
        _masses(ctx), float(al.ego.mass), unprotected(al.kind), float(ctx.config.harm_min_cp),
    )  # fmt: skip
    return Harm(harm, risk)


def harm_numpy(ctx: Context, cp: np.ndarray) -> Harm:
    """Twin of kernels.harm_kernel, by harm_at on the flat pairs."""
    al = ctx.al
    n, p, steps = al.n, al.p, al.steps
    peak = cp.argmax(axis=2)
    peak_cp = np.take_along_axis(cp, peak[..., None], axis=2)[..., 0]
    harm = np.zeros((n, p))
    ni, pi = np.nonzero(peak_cp > ctx.config.harm_min_cp)
    if ni.size:
        harm[ni, pi] = harm_at(al, ni, pi, peak[ni, pi], ctx.config.inflated_footprint)
    risk = np.zeros((n, p, steps))
    idx = np.flatnonzero(cp > 0.0)
    if idx.size:
        risk.ravel()[idx] = cp.ravel()[idx] * harm_at(
            al, *_decode(idx, p, steps), ctx.config.inflated_footprint
        )
    return Harm(harm, risk)


@intermediate("brake", requires=("contact",))
def _brake(ctx: Context) -> np.ndarray:
    return required_deceleration(ctx.al, ctx.get("contact").mask)


# --------------------------------------------------------------------------- metrics


def _first_time(ctx: Context, first: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    steps = ctx.al.steps
    k = first.min(axis=1)
    hit = k < steps
    t = np.where(hit, ctx.al.t[np.minimum(k, steps - 1)], np.inf)
    return t, np.where(hit, first.argmin(axis=1), -1)


@metric(
    "ttc",
    unit="s",
    worse="lower",
    no_conflict=math.inf,
    requires=("contact",),
    limit_range=(0.0, 10.0),
    limit_step=0.1,
    typical_limit=1.5,
)
def ttc(ctx: Context):
    """Time to collision: time (s from t[0]) of the first step at which the ego footprint
    and a prediction's nominal footprint touch or overlap, earliest over predictions;
    inf if they never do on the common horizon."""
    return _first_time(ctx, ctx.get("contact").first)


@metric(
    "wttc",
    unit="s",
    worse="lower",
    no_conflict=math.inf,
    requires=("occupancy_contact",),
    limit_range=(0.0, 10.0),
    limit_step=0.1,
    typical_limit=1.5,
)
def wttc(ctx: Context):
    """Worst time to collision: as ttc but against each prediction's inflated occupancy
    footprint (occ_length x occ_width, never smaller than nominal), which covers the
    prediction uncertainty; worst case over every trace of every agent, so wttc <= ttc."""
    return _first_time(ctx, ctx.get("occupancy_contact").first)


@metric(
    "ttce",
    unit="s",
    worse="lower",
    no_conflict=math.inf,
    requires=("closest",),
    limit_range=(0.0, 10.0),
    limit_step=0.1,
    typical_limit=1.0,
)
def ttce(ctx: Context):
    """Time to closest encounter: the time (s from t[0]) at which the dce is first
    attained, for the prediction behind it (ties: earliest time, then lowest index). With
    contact this is the ttc."""
    c: Closest = ctx.get("closest")
    return ctx.al.t[c.step], c.worst


@metric(
    "dce",
    unit="m",
    worse="lower",
    no_conflict=math.inf,
    requires=("closest",),
    limit_range=(0.0, 20.0),
    limit_step=0.1,
    typical_limit=1.0,
)
def dce(ctx: Context):
    """Distance to closest encounter: smallest distance (m) between the ego's rectangle and a
    prediction's nominal rectangle over the common steps, min over predictions; 0 when they
    touch or overlap."""
    c: Closest = ctx.get("closest")
    return c.distance, c.worst


@metric(
    "cp",
    unit="",
    worse="higher",
    no_conflict=0.0,
    requires=("cp",),
    probability=True,
    typical_limit=0.3,
    log_scale=True,
)
def cp(ctx: Context):
    """Collision probability: per step, the probability that the phantom's centre (Gaussian
    with the predicted mean and covariance) lies in the ego rectangle grown on every side by
    the radius of a disc of the phantom's occupancy footprint, sqrt(occ_length occ_width /
    pi) (nominal footprint with MetricConfig.inflated_footprint False); max over steps and
    predictions. The paper's reference implementation instead averages three Gaussian
    probabilities (the phantom's centre, front and back, with its inflated length) over
    axis-aligned boxes around the ego, one step apart; here the rotated ego rectangle is
    integrated exactly on aligned steps."""
    return _worst_max(ctx.get("cp").cp)


@metric(
    "harm",
    unit="",
    worse="higher",
    no_conflict=0.0,
    requires=("cp", "harm"),
    probability=True,
    typical_limit=0.2,
    log_scale=True,
)
def harm(ctx: Context):
    """Harm: MAIS3+ probability (0..1) of the other party in a collision at each
    prediction's step of highest cp, counted only if that cp exceeds
    MetricConfig.harm_min_cp (0.01); max over predictions. Collision delta-v from both
    speeds and headings, split by masses; unprotected or protected (impact-area) model."""
    return _worst_max(ctx.get("harm").harm)


@metric(
    "risk",
    unit="",
    worse="higher",
    no_conflict=0.0,
    requires=("cp", "harm"),
    probability=True,
    limit_step=0.001,
    typical_limit=0.01,
    log_scale=True,
)
def risk(ctx: Context):
    """Risk: max over steps and predictions of cp x harm at that step."""
    return _worst_max(ctx.get("harm").risk)


@metric(
    "btn",
    unit="",
    worse="higher",
    no_conflict=0.0,
    requires=("brake",),
    limit_range=(0.0, 3.0),
    limit_step=0.05,
    typical_limit=1.0,
)
def btn(ctx: Context):
    """Brake threat number: a_req / ego.max_decel, max over predictions. 0 if the
    trajectory never touches the prediction's nominal footprint (its ttc is inf); otherwise
    a_req is the smallest constant deceleration that, applied from the trajectory's state one
    step ahead (arc length s(1), speed v[1], time t[1]) along its own path, keeps the ego
    behind the contact at every later step (closed form per step, exact; see brake.py);
    inf if contact at step 0 or 1, or contact covering s(1), cannot be avoided by braking.
    Not capped: values above 1 need more than the ego's largest deceleration."""
    return _worst_max(ctx.get("brake") / ctx.al.ego.max_decel)


# ------------------------------------------------------------------------ entry point


def evaluate(
    trajs: TrajectoryBatch,
    preds: PhantomPredictions,
    ego: EgoParams,
    names: Sequence[str] | None = None,
    config: MetricConfig = DEFAULT_CONFIG,
) -> MetricTable:
    """Evaluate the named metrics (default: all registered) of every trajectory against
    every phantom prediction. Raises ValueError for unknown names or mismatched time grids.
    """
    names = metric_names() if names is None else tuple(names)
    unknown = [m for m in names if m not in METRICS]
    if unknown:
        raise ValueError(f"unknown metric(s) {unknown}; known: {', '.join(METRICS)}")
    if len(set(names)) != len(names):
        raise ValueError(f"duplicate metric names in {names}")
    ctx = Context(Aligned.build(trajs, preds, ego), config)
    return _table(ctx, names)


def _table(ctx: Context, names: tuple[str, ...]) -> MetricTable:
    al = ctx.al
    n = al.n
    values = np.empty((n, len(names)))
    worst = np.full((n, len(names)), -1, dtype=np.int64)
    for j, name in enumerate(names):
        m = METRICS[name]
        if al.p == 0 or n == 0:
            values[:, j] = m.no_conflict
        else:
            v, w = m.compute(ctx)
            values[:, j] = v
            worst[:, j] = w
    defined = np.broadcast_to(al.defined[:, None], values.shape)
    values[~defined] = np.nan
    worst[~defined] = -1
    per_step = {}
    if ctx.has("cp"):
        per_step["cp"] = ctx.get("cp").cp.max(axis=1)
    if ctx.has("harm"):
        per_step["risk"] = ctx.get("harm").risk.max(axis=1)
    for v in per_step.values():
        v[~al.defined] = np.nan
    return MetricTable(names, values, worst, defined, per_step)
