"""Label layout: no two label boxes overlap, whatever the crowd; no text is lost."""

from __future__ import annotations

import numpy as np
from hypothesis import given, settings
from hypothesis import strategies as st

from occluscope.layers import frame_drawables
from occluscope.layers.drawables import Labels
from occluscope.layers.labels import box_size, layout, overlaps


def boxes(labels: list[Labels]) -> tuple[np.ndarray, np.ndarray]:
    xy = np.vstack([np.asarray(d.xy).reshape(-1, 2) for d in labels])
    sizes = np.array([box_size(t) for d in labels for t in d.texts]).reshape(-1, 2)
    return xy, sizes


def words(labels: list[Labels]) -> list[str]:
    return sorted(w for d in labels for t in d.texts for w in t.split(" · "))


def test_fully_stacked_labels_are_spread_or_merged():
    same = np.zeros((12, 2))
    a = Labels("obstacles/labels", same[:6], tuple(f"car {i}" for i in range(6)))
    b = Labels("spawn_points/labels", same[6:], ("phantom bicycle",) + ("phantom pedestrian",) * 5)
    out = layout([a, b])
    xy, sizes = boxes(out)
    assert not overlaps(xy, sizes).any()
    assert words(out) == words([a, b])  # every text is still there
    assert [d.name for d in out] == [a.name, b.name]


@settings(max_examples=60, deadline=None)
@given(
    st.lists(
        st.tuples(
            st.floats(-15, 15), st.floats(-15, 15), st.text("abcdefgh ()", min_size=1, max_size=28)
        ),
        min_size=1,
        max_size=30,
    )
)
def test_no_overlap_for_any_crowd(items):
    xy = np.array([(x, y) for x, y, _ in items])
    texts = tuple(t for _, _, t in items)
    out = layout([Labels("x/labels", xy, texts)])
    got_xy, sizes = boxes(out)
    assert not overlaps(got_xy, sizes).any()
    assert words(out) == sorted(w for t in texts for w in t.split(" · "))


def test_real_frames_labels_never_overlap():
    from occluscope.core.simulation import SimConfig, simulate
    from occluscope.scenarios.generate import build

    for name in ("left-turn-cyclist", "parked-cars-pedestrian"):
        run = simulate(build(name), SimConfig(max_time=2.0))
        for f in run.frames:
            labels = [d for ds in frame_drawables(f, run.config).values() for d in ds]
            labels = [d for d in labels if isinstance(d, Labels)]
            xy, sizes = boxes(labels)
            assert not overlaps(xy, sizes).any(), (name, f.step)
