"""Metric values worked out by hand for simple constant-velocity scenes.

Common set-up unless stated otherwise: ego 4.5 m x 1.8 m (half 2.25 x 0.9), centre starting
at the origin heading +x at 10 m/s, dt = 0.1 s, 31 steps (t = 0 .. 3 s), so the ego covers
x in [10t - 2.25, 10t + 2.25], y in [-0.9, 0.9]. All footprints here are axis-aligned, so a
distance is the hypot of the x and y gaps.
"""

from __future__ import annotations

import math

import numpy as np
import pytest

from occluscope.core.metrics import MetricConfig, evaluate, harm_at
from occluscope.core.metrics.aligned import Aligned
from occluscope.core.types import AgentType, EgoParams, PhantomPredictions, TrajectoryBatch

DT = 0.1
STEPS = 31
T = np.arange(STEPS) * DT
EGO = EgoParams()  # 4.5 x 1.8


def ego_straight(v: float = 10.0, y: float = 0.0) -> TrajectoryBatch:
    x = (v * T)[None]
    z = np.zeros_like(x)
    return TrajectoryBatch(t=T, x=x, y=z + y, heading=z, v=z + v, a=z)


def phantom(
    kind: AgentType,
    x0: float,
    y0: float,
    heading: float,
    v: float,
    length: float,
    width: float,
    sigma: float = 0.1,
    occ: tuple[float, float] = (1.0, 1.0),
) -> PhantomPredictions:
    x = (x0 + v * math.cos(heading) * T)[None]
    y = (y0 + v * math.sin(heading) * T)[None]
    cov = np.zeros((1, STEPS, 2, 2))
    cov[..., 0, 0] = cov[..., 1, 1] = sigma**2
    return PhantomPredictions(
        t=T,
        agent=[0],
        spawn=[0],
        kind=[int(kind)],
        length=[length],
        width=[width],
        x=x,
        y=y,
        heading=np.full((1, STEPS), heading),
        v=np.full((1, STEPS), v),
        cov=cov,
        occ_length=np.full((1, STEPS), length * occ[0]),
        occ_width=np.full((1, STEPS), width * occ[1]),
    )


def metrics(trajs, preds, names=None):
    return evaluate(trajs, preds, EGO, names).row(0)


# ---------------------------------------------------------------- pedestrian crossing


def test_pedestrian_crossing_contact():
    # Pedestrian 0.5 x 0.5 at x = 20 walking +y at 2 m/s from y = -5: x in [19.75, 20.25],
    # y in [-5.25 + 2t, -4.75 + 2t].
    # x-overlap: 10t + 2.25 >= 19.75 and 10t - 2.25 <= 20.25 -> t in [1.75, 2.25]
    # y-overlap: -4.75 + 2t >= -0.9 -> t >= 1.925
    # first step with both: t = 2.0 (at 1.9 the top edge is at -0.95 < -0.9)
    m = metrics(ego_straight(), phantom(AgentType.PEDESTRIAN, 20, -5, math.pi / 2, 2.0, 0.5, 0.5))
    assert m["ttc"] == pytest.approx(2.0)
    assert m["dce"] == 0.0
    assert m["ttce"] == pytest.approx(2.0)  # the closest encounter is the first contact
    assert m["wttc"] <= m["ttc"]


def test_pedestrian_crossing_miss():
    # Same pedestrian at 1.4 m/s: its top edge -4.75 + 1.4t reaches -0.9 only at t = 2.75,
    # when the ego's rear (10t - 2.25 = 25.25) is already past x = 20.25: no contact.
    # While the x-ranges overlap (t <= 2.25) the gap is y only, 3.85 - 1.4t; at the last
    # such step t = 2.2 it is 3.85 - 3.08 = 0.77. At t = 2.3: hypot(23 - 2.25 - 20.25,
    # 3.85 - 3.22) = hypot(0.5, 0.63) = 0.80; later steps grow. So DCE = 0.77 at TTCE = 2.2.
    m = metrics(ego_straight(), phantom(AgentType.PEDESTRIAN, 20, -5, math.pi / 2, 1.4, 0.5, 0.5))
    assert m["ttc"] == math.inf
    assert m["wttc"] == math.inf
    assert m["dce"] == pytest.approx(0.77, abs=1e-9)
    assert m["ttce"] == pytest.approx(2.2)
    assert m["btn"] == 0.0  # no contact


# ---------------------------------------------------------------------------- head-on


def test_head_on():
    # Oncoming 4.5 x 1.8 car from x = 50 at 10 m/s: front-to-front gap 50 - 4.5 - 20t closes
    # at t = 2.275 -> first contact step 2.3 (at 2.2 the gap is still 1.5 m).
    m = metrics(ego_straight(), phantom(AgentType.CAR, 50, 0, math.pi, 10.0, 4.5, 1.8))
    assert m["ttc"] == pytest.approx(2.3)
    assert m["dce"] == 0.0


def test_head_on_offset_lane():
    # Same car 2.0 m to the left: y gap 2.0 - 1.8 = 0.2 m, reached once the x-ranges
    # overlap (from t = 2.3; at 2.2 the distance is hypot(1.5, 0.2)).
    m = metrics(ego_straight(), phantom(AgentType.CAR, 50, 2.0, math.pi, 10.0, 4.5, 1.8))
    assert m["ttc"] == math.inf
    assert m["dce"] == pytest.approx(0.2, abs=1e-9)
    assert m["ttce"] == pytest.approx(2.3)


# ---------------------------------------------------------------------- perpendicular


def test_perpendicular_crossing_and_worst_case_footprint():
    # Car 4.8 x 2.0 heading +y at 10 m/s from (25, -20): x in [24, 26], y in
    # [-22.4 + 10t, -17.6 + 10t]. x-overlap from 10t + 2.25 >= 24 (t >= 2.175), y-overlap
    # while -17.6 + 10t >= -0.9 and -22.4 + 10t <= 0.9 (t in [1.67, 2.33]) -> TTC = 2.2.
    # Occupancy 1.2 x 2.5 larger: x in [22.5, 27.5] -> x-overlap from t >= 2.025, y-overlap
    # (half length 2.88) from t >= 1.622 -> WTTC = 2.1.
    p = phantom(AgentType.CAR, 25, -20, math.pi / 2, 10.0, 4.8, 2.0, occ=(1.2, 2.5))
    m = metrics(ego_straight(), p)
    assert m["ttc"] == pytest.approx(2.2)
    assert m["wttc"] == pytest.approx(2.1)


# -------------------------------------------------------------------------------- BTN


def _standing_pedestrian(x: float, y: float = 0.0) -> PhantomPredictions:
    return phantom(AgentType.PEDESTRIAN, x, y, math.pi / 2, 0.0, 0.5, 0.5)


def test_btn_brakes_in_time():
    # Standing pedestrian at x = 15 (x in [14.75, 15.25]): contact while the ego centre s is
    # in [12.5, 17.5]. Coasting reaches it at t = 1.3. Braking starts one step ahead, at
    # s(1) = 1 with v1 = 10 at t = 0.1, so the centre must stay short of 12.5 m: D = 11.5.
    # At tau = t - 0.1 that takes 2 (10 tau - 11.5) / tau^2 while still rolling (rising up
    # to tau = 2 D / v1 = 2.3, a grid step), then the stopping form v1^2 / (2 D) = 100 / 23.
    m = metrics(ego_straight(), _standing_pedestrian(15.0))
    assert m["ttc"] == pytest.approx(1.3)
    assert m["btn"] == pytest.approx(100 / 23 / EGO.max_decel, rel=1e-12)


def test_btn_contact_only_at_horizon_end():
    # Pedestrian at x = 30: zone s in [27.5, 32.5], D = 26.5 from s(1) = 1. The last step
    # (tau = 2.9) binds, still rolling: 2 (29 - 26.5) / 2.9^2 = 0.595 m/s^2.
    m = metrics(ego_straight(), _standing_pedestrian(30.0))
    assert m["btn"] == pytest.approx(5 / 2.9**2 / EGO.max_decel, rel=1e-12)


def test_btn_cannot_brake_in_time():
    # Pedestrian at x = 6: zone s in [3.5, 8.5], D = 2.5 from s(1) = 1: stopping short needs
    # 100 / 5 = 20 m/s^2, more than the ego's largest deceleration.
    m = metrics(ego_straight(), _standing_pedestrian(6.0))
    assert m["btn"] == pytest.approx(20 / EGO.max_decel, rel=1e-12)
    assert m["btn"] >= 1.0


def test_btn_contact_now_is_infinite():
    # The pedestrian already overlaps the ego at t = 0: no braking helps.
    m = metrics(ego_straight(), _standing_pedestrian(1.0))
    assert m["btn"] == math.inf
    assert m["ttc"] == 0.0


def test_btn_standing_ego():
    # v0 = 0: the ego never moves, so contact-free unless the phantom walks into it.
    x = np.zeros((1, STEPS))
    traj = TrajectoryBatch(t=T, x=x, y=x, heading=x, v=x, a=x)
    walker = phantom(AgentType.PEDESTRIAN, 0.0, -5.0, math.pi / 2, 2.0, 0.5, 0.5)
    passer = phantom(AgentType.PEDESTRIAN, 0.0, -5.0, 0.0, 2.0, 0.5, 0.5)
    assert metrics(traj, walker)["btn"] == math.inf
    assert metrics(traj, passer)["btn"] == 0.0


def test_btn_is_per_prediction_max():
    # Two predictions: the larger requirement wins and names the prediction.
    a = _standing_pedestrian(15.0)
    b = _standing_pedestrian(30.0)
    both = PhantomPredictions(
        **{
            f: np.concatenate([getattr(a, f), getattr(b, f)])
            for f in ("agent", "spawn", "kind", "length", "width", "x", "y", "heading", "v")
            + ("cov", "occ_length", "occ_width")
        },
        t=T,
    )
    table = evaluate(ego_straight(), both, EGO, ["btn"])
    assert table.column("btn")[0] == pytest.approx(100 / 23 / EGO.max_decel, rel=1e-12)
    assert table.worst_of("btn")[0] == 0


# ------------------------------------------------------------------------------- harm


def _mass_car(length: float, width: float) -> float:
    return -1333.5 + 526.9 * (length * width) ** 0.8


def _single(trajs, preds, t_index: int, inflated: bool = True) -> float:
    al = Aligned.build(trajs, preds, EGO)
    return float(harm_at(al, np.array([0]), np.array([0]), np.array([t_index]), inflated)[0])


def test_harm_car_side_impact():
    # Ego 4.5 x 1.8 (mass -1333.5 + 526.9 * 8.1^0.8 = 1475.5 kg) at 10 m/s heading +x; a
    # 4.8 x 2.0 car (9.6^0.8 -> 1884.2 kg) at (5, 0) heading +y at 10 m/s. Seen from the car
    # the ego is at 90 deg: side impact (+0.244). pdof = pi/2 + pi, cos = 0, so
    # dv = sqrt(100 + 100) = 14.142 and dv_obs = 1475.5 / 3359.7 * 14.142 = 6.211.
    # p = 1 / (1 + exp(-(-4.457 + 0.177 * 6.211 + 0.244))) = 1 / (1 + exp(3.114)) = 0.0425
    m_e, m_o = _mass_car(4.5, 1.8), _mass_car(4.8, 2.0)
    dv_obs = m_e / (m_e + m_o) * math.sqrt(200.0)
    expected = 1 / (1 + math.exp(-(-4.457 + 0.177 * dv_obs + 0.244)))
    assert expected == pytest.approx(0.0425, abs=5e-4)
    x = np.zeros((1, STEPS))
    traj = TrajectoryBatch(t=T, x=x, y=x, heading=x, v=x + 10, a=x)
    car = phantom(AgentType.CAR, 5.0, 0.0, math.pi / 2, 10.0, 4.8, 2.0)
    assert _single(traj, car, 0) == pytest.approx(expected, rel=1e-9)


def test_harm_phantom_car_mass_from_its_inflated_footprint():
    # The side impact above, with the car's occupancy footprint inflated x1.2 / x1.3 (the
    # reference's short-term factors): 5.76 x 2.6 = 14.976 m^2, mass -1333.5 + 526.9 *
    # 14.976^0.8 = 3259.0 kg. The heavier car takes a smaller share of the delta-v:
    # dv_obs = 1475.3 / 4734.2 * 14.142 = 4.407, p = 1 / (1 + exp(4.457 - 0.177 * 4.407 -
    # 0.244)) = 0.0313. With inflated False the nominal mass (1884.2 kg) is used as before.
    m_e, m_o = _mass_car(4.5, 1.8), _mass_car(5.76, 2.6)
    assert m_o == pytest.approx(3259.0, abs=0.1)
    dv_obs = m_e / (m_e + m_o) * math.sqrt(200.0)
    expected = 1 / (1 + math.exp(-(-4.457 + 0.177 * dv_obs + 0.244)))
    assert expected == pytest.approx(0.0313, abs=1e-4)
    x = np.zeros((1, STEPS))
    traj = TrajectoryBatch(t=T, x=x, y=x, heading=x, v=x + 10, a=x)
    car = phantom(AgentType.CAR, 5.0, 0.0, math.pi / 2, 10.0, 4.8, 2.0, occ=(1.2, 1.3))
    assert _single(traj, car, 0) == pytest.approx(expected, rel=1e-9)
    nominal = m_e / (m_e + _mass_car(4.8, 2.0)) * math.sqrt(200.0)
    assert _single(traj, car, 0, inflated=False) == pytest.approx(
        1 / (1 + math.exp(-(-4.457 + 0.177 * nominal + 0.244))), rel=1e-9
    )
    # The metric follows the configuration (the car now drives through the ego's position,
    # cp 1); a pedestrian's mass (75 kg) does not depend on its footprint.
    through = phantom(AgentType.CAR, 0.0, -5.0, math.pi / 2, 10.0, 4.8, 2.0, occ=(1.2, 1.3))
    on = evaluate(traj, through, EGO, ["harm"]).column("harm")[0]
    off = evaluate(traj, through, EGO, ["harm"], MetricConfig(inflated_footprint=False))
    assert 0 < on < off.column("harm")[0]
    ped = phantom(AgentType.PEDESTRIAN, 5.0, -1.0, math.pi / 2, 1.4, 0.3, 0.5, occ=(1.2, 1.3))
    assert _single(ego_straight(), ped, 0) == _single(ego_straight(), ped, 0, inflated=False)


def test_harm_car_front_and_rear_areas():
    # Car ahead of the ego, driving away (+x): the ego hits its rear (-0.431); driving
    # towards the ego (heading pi): its front (0). Rear: dv = |10 - 5| = 5; front: dv = 15.
    m_e, m_o = _mass_car(4.5, 1.8), _mass_car(4.8, 2.0)
    r = m_e / (m_e + m_o)
    x = np.zeros((1, STEPS))
    traj = TrajectoryBatch(t=T, x=x, y=x, heading=x, v=x + 10, a=x)
    rear = phantom(AgentType.CAR, 6.0, 0.0, 0.0, 5.0, 4.8, 2.0)
    front = phantom(AgentType.CAR, 6.0, 0.0, math.pi, 5.0, 4.8, 2.0)
    assert _single(traj, rear, 0) == pytest.approx(
        1 / (1 + math.exp(-(-4.457 + 0.177 * r * 5.0 - 0.431))), rel=1e-9
    )
    assert _single(traj, front, 0) == pytest.approx(
        1 / (1 + math.exp(-(-4.457 + 0.177 * r * 15.0))), rel=1e-9
    )


def test_harm_car_pedestrian():
    # Pedestrian (75 kg) crossing at 1.4 m/s, ego at 10 m/s: cos(pdof) = 0, dv = sqrt(100 +
    # 1.96) = 10.098, dv_obs = 1475.5 / 1550.5 * 10.098 = 9.609,
    # p = 1 / (1 + exp(3.164 - 0.288 * 9.609)) = 1 / (1 + exp(0.397)) = 0.402
    m_e = _mass_car(4.5, 1.8)
    dv_obs = m_e / (m_e + 75.0) * math.sqrt(101.96)
    expected = 1 / (1 + math.exp(3.164 - 0.288 * dv_obs))
    assert expected == pytest.approx(0.402, abs=1e-3)
    ped = phantom(AgentType.PEDESTRIAN, 5.0, -1.0, math.pi / 2, 1.4, 0.3, 0.5)
    assert _single(ego_straight(), ped, 0) == pytest.approx(expected, rel=1e-9)


def test_harm_metric_at_peak_cp_and_risk():
    # Standing pedestrian on the lane with a small covariance: cp reaches 1 while the ego
    # covers it, first at the first such step; harm there: dv = 10 (pedestrian at rest),
    # dv_obs = 0.9516 * 10, p = 1 / (1 + exp(3.164 - 0.288 * 9.516)) = 0.396 = risk (cp 1).
    m_e = _mass_car(4.5, 1.8)
    expected = 1 / (1 + math.exp(3.164 - 0.288 * m_e / (m_e + 75.0) * 10.0))
    m = metrics(ego_straight(), _standing_pedestrian(15.0))
    assert m["cp"] == pytest.approx(1.0, abs=1e-9)
    assert m["harm"] == pytest.approx(expected, rel=1e-9)
    assert m["risk"] == pytest.approx(expected, rel=1e-6)


def test_harm_needs_cp_above_one_percent():
    # Pedestrian 3 m beside the lane, sigma 0.5: the inflated ego rectangle (half width
    # 0.9 + sqrt(0.25 / pi) = 1.18) is 1.82 m = 3.6 sigma away -> cp ~ 1.6e-4 < 0.01.
    m = metrics(ego_straight(), phantom(AgentType.PEDESTRIAN, 15, 3.0, 0.0, 0.0, 0.5, 0.5, 0.5))
    assert 0 < m["cp"] < 0.01
    assert m["harm"] == 0.0
    assert 0 < m["risk"] < m["cp"]
