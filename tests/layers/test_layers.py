"""Layers are pure functions from a real short run to named, batched drawables."""

from __future__ import annotations

import dataclasses
import subprocess
import sys

import numpy as np
import pytest

from occluscope.core.events import Event, EventKind
from occluscope.layers import LAYERS, all_frame_drawables, frame_drawables, static_drawables
from occluscope.layers import drawables as dr
from occluscope.layers.phantoms import sigma_ellipses
from occluscope.layers.plots import event_markers, step_scalars, velocity_profile
from occluscope.layers.trajectories import CLASSES, classify


@pytest.fixture(scope="module")
def run():
    from occluscope.core.simulation import SimConfig, simulate
    from occluscope.scenarios.generate import build

    # 3 s: long enough for the phantom cyclist behind the waiting car (from 2.6 s on)
    return simulate(build("left-turn-cyclist"), SimConfig(max_time=3.0))


def by_name(ds):
    out = {d.name: d for d in ds}
    assert len(out) == len(ds), "drawable names must be unique"
    return out


def test_layer_names_and_order():
    assert LAYERS == (
        "road",
        "visibility",
        "conflict_zones",
        "memory",
        "spawn_points",
        "phantoms",
        "trajectories",
        "obstacles",
        "ego",
    )


def test_static_drawables_are_the_road(run):
    names = [d.name for d in static_drawables(run)]
    assert names == ["road/lanelets", "road/boundaries", "road/goal", "road/reference"]
    assert [d.name for d in static_drawables((run.world, run.reference))] == names
    ref = by_name(static_drawables(run))["road/reference"]
    np.testing.assert_allclose(ref.strips[0], run.reference.xy)
    bounds = by_name(static_drawables(run))["road/boundaries"]
    assert len(bounds.strips) == 2 * len(run.world.road.lanelets)


def test_frame_layers_keyed_and_named_stably(run):
    first = None
    for f in run.frames:
        layers = frame_drawables(f, run.config)
        assert tuple(layers) == LAYERS[1:]
        names = set()
        for layer, ds in layers.items():
            for d in ds:
                assert d.name.startswith(f"{layer}/")
                names.add(d.name)
        first = first or names
        assert names == first, "every step draws the same names (empty ones included)"
    assert {"visibility/visible", "obstacles/hidden", "trajectories/valid"} <= first


def test_one_trajectory_drawable_per_verdict_class(run):
    for f in run.frames:
        ds = by_name(frame_drawables(f, run.config)["trajectories"])
        assert set(ds) == {f"trajectories/{c}" for c in CLASSES} | {"trajectories/chosen"}
        masks = classify(f.feasible, f.collision_free, f.valid)
        total = sum(int(m.sum()) for m in masks.values())
        assert total == f.candidates.n  # the classes partition the candidates
        finite = np.all(np.isfinite(f.candidates.x) & np.isfinite(f.candidates.y), axis=1)
        for c in CLASSES:
            d = ds[f"trajectories/{c}"]
            assert isinstance(d, dr.Lines)
            assert len(d.strips) == int((masks[c] & finite).sum())
        chosen = ds["trajectories/chosen"]
        assert len(chosen.strips) == 1
        np.testing.assert_allclose(chosen.strips[0][:, 0], f.candidates.x[f.chosen])
        np.testing.assert_allclose(chosen.strips[0][:, 1], f.candidates.y[f.chosen])


def test_colours(run):
    ds = by_name(all_frame_drawables(run.frames[0], run.config))
    assert ds["visibility/visible"].color == dr.hex_color("81AF82")
    assert ds["visibility/occluded_obstacles"].color == dr.hex_color("DC8282")
    assert ds["visibility/occluded_boundary"].color == dr.hex_color("DBBC82")
    assert ds["trajectories/valid"].colors == dr.VALID
    assert ds["trajectories/invalid_occlusion"].colors == dr.INVALID_OCCLUSION
    assert ds["trajectories/infeasible"].colors == dr.INFEASIBLE
    assert ds["trajectories/colliding"].colors == dr.COLLIDING
    assert ds["trajectories/chosen"].colors == dr.CHOSEN
    assert ds["obstacles/hidden"].colors == dr.HIDDEN
    assert ds["obstacles/hidden"].opacity < ds["obstacles/detected"].opacity


def test_obstacles_detected_and_hidden_apart(run):
    saw_hidden = False
    for f in run.frames:
        ds = by_name(frame_drawables(f, run.config)["obstacles"])
        hidden, det = ds["obstacles/hidden"], ds["obstacles/detected"]
        assert len(hidden.xy) == len(f.hidden)
        assert len(det.xy) == f.obstacles.n - len(f.hidden)
        for oid in f.hidden:
            i = int(np.flatnonzero(f.obstacles.ids == oid)[0])
            assert np.any(
                np.all(np.isclose(hidden.xy, [f.obstacles.x[i], f.obstacles.y[i]]), axis=1)
            )
        saw_hidden |= len(f.hidden) > 0
    assert saw_hidden, "the scenario hides a cyclist at the start"


def test_counts_match_frame(run):
    for f in run.frames:
        ds = by_name(all_frame_drawables(f, run.config))
        assert len(ds["spawn_points/points"].xy) == f.spawn.n
        assert len(ds["spawn_points/labels"].texts) == min(f.spawn.n, 24)
        n_agents = len(set(f.predictions.agent.tolist()))
        assert len(ds["phantoms/footprints"].xy) == n_agents
        assert len(ds["ego/body"].xy) == 1
        np.testing.assert_allclose(ds["ego/body"].xy[0], [f.ego.x, f.ego.y])


def test_uncertainty_is_two_sigma_and_grows():
    cov = np.array([[[4.0, 0.0], [0.0, 1.0]], [[1.0, 0.0], [0.0, 9.0]]])
    half, angle = sigma_ellipses(cov)
    np.testing.assert_allclose(half, [[4.0, 2.0], [6.0, 2.0]])
    np.testing.assert_allclose(np.abs(np.cos(angle)), [1.0, 0.0], atol=1e-12)


def test_phantom_ellipses_along_horizon(run):
    frames = [f for f in run.frames if f.predictions.n]
    assert frames, "the run places a phantom cyclist behind the waiting car"
    f = frames[0]
    ell = by_name(frame_drawables(f, run.config)["phantoms"])["phantoms/uncertainty"]
    assert len(ell.xy) > 0
    area = ell.half_axes[:, 0] * ell.half_axes[:, 1]
    k = len(ell.xy) // max(f.predictions.n, 1)
    if k >= 2:  # the first trace's ellipses, in horizon order, never shrink
        assert np.all(np.diff(area[:k]) >= -1e-12)


def test_collision_marker_only_on_collision(run):
    f = run.frames[0]
    ego = by_name(frame_drawables(f, run.config)["ego"])
    if not any(e.kind == EventKind.COLLISION for e in f.events):
        assert len(ego["ego/collision"].xy) == 0
    hit = dataclasses.replace(f, events=(Event.collision("car", 101),))
    ego = by_name(frame_drawables(hit, run.config)["ego"])
    assert len(ego["ego/collision"].xy) == 1


def test_plot_data(run):
    prof = velocity_profile(run)
    assert len(prof.s) == len(prof.v) == len(run.frames)
    np.testing.assert_allclose(prof.v, [f.ego.v for f in run.frames])
    marks = event_markers(run)
    assert len(marks) == sum(len(f.events) for f in run.frames)
    sc = step_scalars(run.frames[0])
    assert sc["motion/velocity"] == run.frames[0].ego.v
    assert {"counts/valid", "counts/candidates"} <= set(sc)
    assert any(k.startswith("timings/") for k in sc)


def test_layers_import_no_renderer():
    code = (
        "import sys; import occluscope.layers as L; "
        "import occluscope.layers.plots, occluscope.layers.road; "
        "assert 'viser' not in sys.modules and 'rerun' not in sys.modules, 'renderer imported'"
    )
    subprocess.run([sys.executable, "-c", code], check=True)


def test_viser_sink_nodes(run):
    viser = pytest.importorskip("viser")
    from occluscope.layers.viser_sink import ViserSink, camera_pose, frame_camera

    server = viser.ViserServer(host="127.0.0.1", port=0, verbose=False)
    try:
        sink = ViserSink(server.scene)
        with server.atomic():
            sink.draw(static_drawables(run), group="static")
            frame = all_frame_drawables(run.frames[0], run.config)
            sink.draw(frame, group="frame")
        assert sink.names == {d.name for d in frame} | {d.name for d in static_drawables(run)}
        assert sink.node_names("visibility/visible") == [
            "/visibility/visible",
            "/visibility/visible/outline",
        ]
        with server.atomic():
            sink.draw([d for d in frame if d.name != "phantoms/routes"], group="frame")
        assert "phantoms/routes" not in sink.names
        assert "road/lanelets" in sink.names  # other groups untouched
        sink.set_layer_visible("obstacles", False)
        assert not sink.layer_visible("obstacles")
        pose = frame_camera(server, run.world.road.bounds)
        assert pose == camera_pose(run.world.road.bounds)
    finally:
        server.stop()


def test_conflict_zones_layer(run):
    """Where the ego must not come to rest: the known road users' predicted footprints and
    the phantoms', as two polygons of the layer."""
    f = next(f for f in run.frames if f.zones is not None and f.zones.n)
    ds = by_name(frame_drawables(f, run.config)["conflict_zones"])
    known, phantoms = ds["conflict_zones/known"], ds["conflict_zones/phantoms"]
    assert known.geometry.area > 0 or phantoms.geometry.area > 0
    assert known.geometry.area == pytest.approx(f.zones.area(phantom=False).area)
    # every zone rectangle lies inside the drawn polygons
    from occluscope.core.shapes import rectangles

    rects = rectangles(f.zones.x, f.zones.y, f.zones.heading, f.zones.length, f.zones.width)
    drawn = known.geometry.union(phantoms.geometry)
    assert all(drawn.buffer(1e-6).covers(r) for r in rects)
    empty = dataclasses.replace(f, zones=None)
    assert all(d.geometry.is_empty for d in frame_drawables(empty, run.config)["conflict_zones"])
