"""Where labels go so that they never print over each other.

Labels are drawn at a fixed height in map metres (they grow and shrink with the zoom, so
a layout that holds at one zoom holds at all). `layout(labels)` moves each label to the
first free spot around its anchor (above, below, beside, then further out) and, when a
crowd leaves no free spot, merges it into the label that blocks it ("a · b"); the result
is re-laid until no two label boxes overlap.
"""

from __future__ import annotations

from dataclasses import replace

import numpy as np

from .drawables import Labels

HEIGHT = 0.9  # m: the font height of scene labels
CHAR = 0.6  # a character's width in font heights (a conservative sans-serif average)
PAD = 1.0  # font heights added to the width for the label's padding
BOX = 1.6  # a label's box height in font heights
RINGS = 3  # how far out (in box heights) a label may move from its anchor
# Offsets in (box widths, box heights): above, below, right, left, the diagonals.
DIRECTIONS = np.array(
    [[0, 1], [0, -1], [0.6, 0], [-0.6, 0], [0.6, 1], [-0.6, 1], [0.6, -1], [-0.6, -1]], float
)


def box_size(text: str, height: float = HEIGHT) -> tuple[float, float]:
    """(width, height) in m of a label's box."""
    return (height * (CHAR * len(text) + PAD), height * BOX)


def overlaps(centres: np.ndarray, sizes: np.ndarray) -> np.ndarray:
    """(N, N) True where the boxes (centre, (w, h)) of two different labels overlap."""
    c = np.asarray(centres, float).reshape(-1, 2)
    s = np.asarray(sizes, float).reshape(-1, 2)
    dx = np.abs(c[:, None, 0] - c[None, :, 0]) < (s[:, None, 0] + s[None, :, 0]) / 2
    dy = np.abs(c[:, None, 1] - c[None, :, 1]) < (s[:, None, 1] + s[None, :, 1]) / 2
    out = dx & dy
    np.fill_diagonal(out, False)
    return out


def _place(anchors: np.ndarray, texts: list[str], height: float):
    """Greedy placement; returns (centres, None) or (None, (i, j)): label i found no free
    spot and label j blocks its first choice."""
    placed_c: list[np.ndarray] = []
    placed_s: list[tuple[float, float]] = []
    for i, (a, t) in enumerate(zip(anchors, texts, strict=True)):
        w, h = box_size(t, height)
        first = None
        for ring in range(1, RINGS + 1):
            cand = a + ring * DIRECTIONS * np.array([w, h])
            if not placed_c:
                placed_c.append(cand[0])
                placed_s.append((w, h))
                break
            pc, ps = np.array(placed_c), np.array(placed_s)
            free = ~np.any(
                (np.abs(cand[:, None, 0] - pc[None, :, 0]) < (w + ps[None, :, 0]) / 2)
                & (np.abs(cand[:, None, 1] - pc[None, :, 1]) < (h + ps[None, :, 1]) / 2),
                axis=1,
            )
            if first is None:
                hit = np.flatnonzero(
                    (np.abs(cand[0, 0] - pc[:, 0]) < (w + ps[:, 0]) / 2)
                    & (np.abs(cand[0, 1] - pc[:, 1]) < (h + ps[:, 1]) / 2)
                )
                first = int(hit[0]) if hit.size else None
            if free.any():
                placed_c.append(cand[int(np.argmax(free))])
                placed_s.append((w, h))
                break
        else:
            return None, (i, first if first is not None else i - 1)
    return np.array(placed_c).reshape(-1, 2), None


def layout(labels: list[Labels], height: float = HEIGHT) -> list[Labels]:
    """The same Labels drawables with positions that never overlap (merged texts stay in
    the drawable of the label they were merged into; a drawable may end up empty)."""
    owner: list[int] = []
    anchors: list[np.ndarray] = []
    texts: list[str] = []
    for k, d in enumerate(labels):
        xy = np.asarray(d.xy, float).reshape(-1, 2)
        for i in range(min(len(xy), len(d.texts))):
            if np.all(np.isfinite(xy[i])):
                owner.append(k)
                anchors.append(xy[i])
                texts.append(str(d.texts[i]))
    a = np.array(anchors, float).reshape(-1, 2)
    while True:
        centres, clash = _place(a, texts, height)
        if clash is None:
            break
        i, j = clash  # i joins j's label, at j's anchor
        texts[j] = f"{texts[j]} · {texts[i]}"
        del texts[i], owner[i]
        a = np.delete(a, i, axis=0)
    out = []
    for k, d in enumerate(labels):
        idx = [n for n, o in enumerate(owner) if o == k]
        out.append(
            replace(
                d,
                xy=centres[idx].reshape(-1, 2) if idx else np.zeros((0, 2)),
                texts=tuple(texts[n] for n in idx),
            )
        )
    return out
