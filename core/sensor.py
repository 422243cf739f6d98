"""The sensor model: visible and occluded areas, kept apart by cause.

    A_v = (A_r ∩ A_L) minus (A_b ∪ A_o)

A_r is the sensor sector (radius, opening angle) around the ego pose, A_L the drivable
area. A_b is what the road's own boundary hides: the paper's conservative assumption that
buildings line the streets, so the sensor never sees past the road edge and a corner hides
the crossing street. It is computed exactly by casting rays from the sensor to every
boundary vertex (and just beside it) plus evenly spaced rays for the range arc. A_o is the
union of the shadows obstacles cast inside what the boundary leaves visible.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np
import shapely
from shapely.geometry.base import BaseGeometry

from .shapes import EMPTY, overlay_polygons
from .types import ObstacleSet
from .world import RoadMap


@dataclass(frozen=True)
class SensorConfig:
    """radius in m; fov (opening angle) in deg, centred on the ego heading; arc_step in
    deg: ray spacing along the range arc.

    Detection. min_visible_fraction 0 (the default, as the paper's reference
    implementation): a road user is detected as soon as any part of its footprint comes
    within touch_margin m of the visible area (the reference grows the visible area by
    1 cm before its test). A fraction in (0, 1] asks for that share of the footprint to be
    visible instead (0.5: half of it), which detects emerging road users later.
    """

    radius: float = 50.0
    fov: float = 360.0
    min_visible_fraction: float = 0.0
    arc_step: float = 2.0
    touch_margin: float = 0.01

    def __post_init__(self) -> None:
        if not (np.isfinite(self.radius) and self.radius > 0):
            raise ValueError(f"sensor radius must be positive, got {self.radius!r}")
        if not (0 < self.fov <= 360):
            raise ValueError(f"sensor opening angle must be in (0, 360] deg, got {self.fov!r}")
        if not (0 <= self.min_visible_fraction <= 1):
            raise ValueError("min_visible_fraction must be in [0, 1] (0: any part touches)")
        if not (np.isfinite(self.touch_margin) and self.touch_margin >= 0):
            raise ValueError("touch_margin must be a non-negative number of metres")
        if not (0 < self.arc_step <= 30):
            raise ValueError("arc_step must be in (0, 30] deg")


@dataclass(frozen=True)
class BoundaryView:
    """What the road boundary lets the sensor see from one pose.

    origin (2,), heading (rad); in_range: sensor sector ∩ road; visible: the part of
    in_range not hidden by the road boundary; occluded: in_range minus visible (A_b).
    """

    origin: np.ndarray
    heading: float
    in_range: BaseGeometry
    visible: BaseGeometry
    occluded: BaseGeometry


@dataclass(frozen=True)
class Visibility:
    """The sensor model's output for one pose and one set of occluding obstacles.

    visible: A_v; occluded_obstacles: A_o (inside the boundary-visible area, behind
    obstacles, obstacle footprints excluded); occluded_boundary: A_b; in_range: A_r ∩ A_L.
    obstacle_ids: (K,) ids of the occluders within range; shadows: K geometries (the road
    area each one hides, footprint excluded); visible_fraction: (K,) share of each
    footprint that is visible; detected: ids the sensor detects (see SensorConfig).
    """

    origin: np.ndarray
    heading: float
    in_range: BaseGeometry
    visible: BaseGeometry
    occluded_obstacles: BaseGeometry
    occluded_boundary: BaseGeometry
    obstacle_ids: np.ndarray
    shadows: tuple[BaseGeometry, ...]
    visible_fraction: np.ndarray
    detected: tuple[int, ...]
    boundary_visible: BaseGeometry = field(default=EMPTY)

    @property
    def occluded(self) -> BaseGeometry:
        # The two parts touch along the visible area's edges; floating-point overlay
        # sometimes loses one of them there (a whole 406 m^2 shadow, once in ~1000 random
        # scenes). Snap rounding on a 1e-9 m grid is robust (it may collapse slivers to
        # lines, which overlay_polygons drops).
        u = shapely.union(self.occluded_obstacles, self.occluded_boundary, grid_size=1e-9)
        return overlay_polygons(u)

    def shadow_of(self, obstacle_id: int) -> BaseGeometry:
        hit = np.flatnonzero(self.obstacle_ids == obstacle_id)
        return self.shadows[int(hit[0])] if hit.size else EMPTY


@dataclass(frozen=True)
class Shadows:
    """The occluding obstacles seen from one pose, before the area polygons are built.

    origin (2,); ids (K,) of the obstacles within range; footprints (K,) and regions (K,)
    object arrays: each footprint and the road-independent region it hides (footprint
    excluded, up to beyond the range); union: the union of the regions;
    visible_fraction (K,) and detected as in Visibility.
    """

    origin: np.ndarray
    ids: np.ndarray
    footprints: np.ndarray
    regions: np.ndarray
    union: BaseGeometry
    visible_fraction: np.ndarray
    detected: tuple[int, ...]


def _boundary_edges(area: BaseGeometry) -> np.ndarray:
    """(E, 2, 2) segments of every ring (exteriors and holes) of a (multi)polygon."""
    rings = []
    for poly in getattr(area, "geoms", [area]):
        if poly.geom_type != "Polygon" or poly.is_empty:
            continue
        rings.append(np.asarray(poly.exterior.coords))
        rings.extend(np.asarray(r.coords) for r in poly.interiors)
    segs = [np.stack([r[:-1], r[1:]], axis=1) for r in rings if len(r) > 1]
    if not segs:
        return np.zeros((0, 2, 2))
    e = np.concatenate(segs)
    keep = np.linalg.norm(e[:, 1] - e[:, 0], axis=1) > 1e-9
    return e[keep]


def _arc_angles(heading: float, fov_deg: float, step: float) -> np.ndarray:
    """Angles of the range arc's vertices; the sector polygon and the visibility rays
    share them, so the two arcs coincide exactly (no slivers between them)."""
    if fov_deg >= 360:
        n = int(np.ceil(360.0 / step))
        return heading + np.linspace(-np.pi, np.pi, n, endpoint=False)
    half = np.radians(fov_deg) / 2
    n = max(int(np.ceil(fov_deg / step)), 2) + 1
    return heading + np.linspace(-half, half, n)


def _sector(origin: np.ndarray, heading: float, radius: float, fov_deg: float, step: float):
    ang = _arc_angles(heading, fov_deg, step)
    arc = origin + radius * np.column_stack([np.cos(ang), np.sin(ang)])
    if fov_deg >= 360:
        return shapely.Polygon(arc)
    return shapely.Polygon(np.vstack([origin, arc]))


class SensorModel:
    """Built once per road map; `view` is a pure function of pose and obstacles."""

    def __init__(self, road: RoadMap, config: SensorConfig | None = None) -> None:
        self.road = road
        self.config = config or SensorConfig()
        self._edges = _boundary_edges(road.drivable)
        shapely.prepare(road.drivable)
        self._rim = road.drivable.boundary
        shapely.prepare(self._rim)

    def boundary_view(self, origin: np.ndarray, heading: float) -> BoundaryView:
        cfg = self.config
        o = np.asarray(origin, dtype=np.float64)
        sector = _sector(o, heading, cfg.radius, cfg.fov, cfg.arc_step)
        in_range = shapely.intersection(self.road.drivable, sector)
        if in_range.is_empty:
            return BoundaryView(o, heading, EMPTY, EMPTY, EMPTY)
        star = self._visibility_polygon(o, heading)
        pt = shapely.Point(o)
        if self.road.drivable.contains(pt) and not shapely.dwithin(self._rim, pt, 1e-6):
            # Rays stop at road edges and at the range: the star lies inside in_range.
            # (Not from on an edge: rays leaving the road there meet no wall at all.)
            visible = star
        else:
            visible = overlay_polygons(shapely.intersection(in_range, star))
        occluded = overlay_polygons(shapely.difference(in_range, visible))
        return BoundaryView(o, heading, in_range, visible, occluded)

    def _visibility_polygon(self, o: np.ndarray, heading: float) -> BaseGeometry:
        """Star-shaped region visible from o when every road edge is a wall."""
        cfg = self.config
        r = cfg.radius
        e = self._edges
        # Keep the edges that come within range of the sensor.
        a, b = e[:, 0], e[:, 1]
        ab = b - a
        u = np.clip(np.einsum("ij,ij->i", o - a, ab) / np.einsum("ij,ij->i", ab, ab), 0, 1)
        dist = np.linalg.norm(a + u[:, None] * ab - o, axis=1)
        e = e[dist < r]
        a, b = e[:, 0], e[:, 1]
        eps = 1e-4
        verts = np.concatenate([a, b]) if len(e) else np.zeros((0, 2))
        vd = np.linalg.norm(verts - o, axis=1)
        verts = verts[vd < r * 1.0001]
        # Where edges cross the range circle, so the region's corners there are exact.
        if len(e):
            ab = b - a
            ao = a - o
            qa = np.einsum("ij,ij->i", ab, ab)
            qb = 2 * np.einsum("ij,ij->i", ao, ab)
            qc = np.einsum("ij,ij->i", ao, ao) - r * r
            disc = qb * qb - 4 * qa * qc
            ok = disc >= 0
            sq = np.sqrt(np.where(ok, disc, 0.0))
            w = np.concatenate([(-qb - sq) / (2 * qa), (-qb + sq) / (2 * qa)])
            okw = np.concatenate([ok, ok]) & (w >= 0) & (w <= 1)
            cross_pts = np.concatenate([a, a]) + w[:, None] * np.concatenate([ab, ab])
            verts = np.vstack([verts, cross_pts[okw]])
        va = np.arctan2(verts[:, 1] - o[1], verts[:, 0] - o[0])
        arc_ang = _arc_angles(heading, cfg.fov, cfg.arc_step)
        # Just beside each vertex, not through it: a ray through a corner seen edge-on
        # would make a zero-width spike (an invalid polygon).
        ang = np.concatenate([va - eps, va + eps, arc_ang])
        full = cfg.fov >= 360
        if not full:
            half = np.radians(cfg.fov) / 2
            rel = (ang - heading + np.pi) % (2 * np.pi) - np.pi
            ang = ang[np.abs(rel) <= half]
            ang = np.concatenate([ang, [heading - half, heading + half]])
            ang = heading + ((ang - heading + np.pi) % (2 * np.pi) - np.pi)
        ang = np.unique((ang - heading + np.pi) % (2 * np.pi) - np.pi) + heading
        d = np.column_stack([np.cos(ang), np.sin(ang)])
        t = np.full(len(ang), r)
        hit_edge = np.full(len(ang), -1)
        if len(e):
            t, hit_edge = cast_rays(d, a, b, o, r)
        pts = o + d * t[:, None]
        # Rays landing on the same wall as both neighbours add only collinear points.
        same = (
            (hit_edge >= 0)
            & (hit_edge == np.roll(hit_edge, 1))
            & (hit_edge == np.roll(hit_edge, -1))
        )
        if not full:
            same[[0, -1]] = False
        pts = pts[~same]
        if not full:
            pts = np.vstack([o, pts])
        poly = shapely.Polygon(pts)
        if not poly.is_valid:
            poly = shapely.make_valid(poly)
        return poly

    def shadows(
        self,
        origin: np.ndarray,
        heading: float,
        obstacles: ObstacleSet,
        boundary: BoundaryView | None = None,
        reuse: Shadows | None = None,
    ) -> Shadows:
        """The obstacles' shadows and which obstacles the sensor detects, without the
        visible / occluded area polygons (detection needs only these).

        `boundary`: a boundary view of the same pose to reuse. `reuse`: shadows computed
        from the same pose for a set of obstacles that contains these ones (with the same
        footprints): their shadow regions are taken over instead of being rebuilt.
        """
        bv = boundary if boundary is not None else self.boundary_view(origin, heading)
        return self._shadows(bv, obstacles, reuse)

    def view(
        self,
        origin: np.ndarray,
        heading: float,
        obstacles: ObstacleSet,
        boundary: BoundaryView | None = None,
        shadows: Shadows | None = None,
    ) -> Visibility:
        """Visible and occluded areas from a sensor pose, with `obstacles` as occluders.

        Pass a `boundary` view computed for the same pose to reuse it (the closed loop
        evaluates ground truth and the detected subset from one pose), and `shadows` of
        the same pose for these or more obstacles (see `shadows`).
        """
        bv = boundary if boundary is not None else self.boundary_view(origin, heading)
        sh = self._shadows(bv, obstacles, shadows)
        if not sh.ids.size or bv.in_range.is_empty:
            visible, occ_obst, hidden = bv.visible, EMPTY, tuple(EMPTY for _ in sh.ids)
        else:
            fp_union = shapely.union_all(sh.footprints)
            occ_obst = overlay_polygons(shapely.intersection(bv.visible, sh.union))
            visible = overlay_polygons(
                shapely.difference(bv.visible, shapely.union(sh.union, fp_union))
            )
            hidden = tuple(shapely.intersection(sh.regions, bv.visible))
        return Visibility(
            bv.origin,
            bv.heading,
            bv.in_range,
            visible,
            occ_obst,
            bv.occluded,
            sh.ids,
            hidden,
            sh.visible_fraction,
            sh.detected,
            bv.visible,
        )

    def _shadows(self, bv: BoundaryView, obstacles: ObstacleSet, reuse: Shadows | None):
        cfg = self.config
        o = bv.origin
        if obstacles.n:
            dist = np.hypot(obstacles.x - o[0], obstacles.y - o[1])
            reach = dist - 0.5 * np.hypot(obstacles.length, obstacles.width)
            near = np.flatnonzero(reach < cfg.radius)
        else:
            near = np.zeros(0, int)
        ids = obstacles.ids[near]
        fps = np.empty(len(near), dtype=object)
        fps[:] = [obstacles.footprints[i] for i in near]
        if bv.in_range.is_empty or not len(near):
            hidden_nothing = np.full(len(near), EMPTY, dtype=object)
            return Shadows(o, ids, fps, hidden_nothing, EMPTY, np.zeros(len(near)), ())
        if reuse is not None and not np.array_equal(reuse.origin, o):
            raise ValueError("shadows to reuse were computed from another pose")
        if reuse is not None and np.array_equal(reuse.ids, ids):
            return reuse
        regions = np.empty(len(near), dtype=object)
        known = np.zeros(len(near), bool)
        if reuse is not None:
            pos = {int(i): j for j, i in enumerate(reuse.ids)}
            hit = [pos.get(int(i), -1) for i in ids]
            known = np.array(hit) >= 0
            regions[known] = reuse.regions[np.array(hit)[known]]
        if not known.all():
            todo = np.flatnonzero(~known)
            hulls = _shadow_hulls(o, list(fps[todo]), cfg.radius)
            regions[todo] = shapely.difference(hulls, fps[todo])
        union = shapely.union_all(regions)
        # Detection: an obstacle's own shadow never covers its footprint, so a footprint
        # is seen where it lies in the boundary-visible area outside every shadow.
        seen_region = shapely.difference(bv.in_range, shapely.union(union, bv.occluded))
        areas = shapely.area(fps)
        seen = shapely.area(shapely.intersection(fps, seen_region))
        frac = np.where(areas > 0, seen / np.maximum(areas, 1e-12), 0.0)
        if cfg.min_visible_fraction > 0:
            hit = frac >= cfg.min_visible_fraction
        else:
            hit = shapely.dwithin(fps, seen_region, cfg.touch_margin)
        detected = tuple(int(i) for i in ids[hit])
        return Shadows(o, ids, fps, regions, union, frac, detected)


def cast_rays(
    d: np.ndarray, a: np.ndarray, b: np.ndarray, o: np.ndarray, r: float
) -> tuple[np.ndarray, np.ndarray]:
    """Distance (K,) along each ray from o in the unit directions d (K, 2) to the first
    edge a-b (E, 2) it meets, capped at r, and that edge's index (-1 where none is nearer
    than r): compiled (core.frenet_kernels.cast_rays_kernel), or `cast_rays_numpy`."""
    from .metrics import _jit

    if not _jit.enabled():
        return cast_rays_numpy(d, a, b, o, r)
    from .frenet_kernels import cast_rays_kernel

    c = np.ascontiguousarray
    return cast_rays_kernel(c(d), c(b - a), c(a - o), float(r))


def cast_rays_numpy(
    d: np.ndarray, a: np.ndarray, b: np.ndarray, o: np.ndarray, r: float
) -> tuple[np.ndarray, np.ndarray]:
    """Twin of cast_rays' kernel, over the (ray, edge) matrix."""
    ab = b - a
    ao = a - o
    den = d[:, None, 0] * ab[None, :, 1] - d[:, None, 1] * ab[None, :, 0]
    with np.errstate(divide="ignore", invalid="ignore", over="ignore"):
        tt = (ao[None, :, 0] * ab[None, :, 1] - ao[None, :, 1] * ab[None, :, 0]) / den
        w = (ao[None, :, 0] * d[:, None, 1] - ao[None, :, 1] * d[:, None, 0]) / den
    hit = (np.abs(den) > 1e-12) & (tt > 1e-7) & (w >= -1e-9) & (w <= 1 + 1e-9)
    tt = np.where(hit, tt, np.inf)
    j = np.argmin(tt, axis=1)
    tj = tt[np.arange(len(d)), j]
    inner = tj < r
    return np.where(inner, tj, r), np.where(inner, j, -1)


def _shadow_hulls(o: np.ndarray, fps: list[BaseGeometry], radius: float) -> np.ndarray:
    """Per footprint, the region hidden behind it up to beyond the sensor range
    (footprint included): the convex hull of its vertices and far points on rays
    through them, with intermediate far points so wide obstacles are covered too.
    Vectorised over the footprints."""
    far = radius * 1.2
    fp_arr = np.array(fps, dtype=object)
    m = len(fps)
    v, owner = shapely.get_coordinates(shapely.convex_hull(fp_arr), return_index=True)
    rel = v - o
    count = np.bincount(owner, minlength=m)
    mean_x = np.bincount(owner, rel[:, 0], minlength=m) / np.maximum(count, 1)
    mean_y = np.bincount(owner, rel[:, 1], minlength=m) / np.maximum(count, 1)
    c = np.arctan2(mean_y, mean_x)
    ang = (np.arctan2(rel[:, 1], rel[:, 0]) - c[owner] + np.pi) % (2 * np.pi) - np.pi
    starts = np.r_[0, np.cumsum(count)[:-1]]
    lo = np.minimum.reduceat(ang, starts)
    hi = np.maximum.reduceat(ang, starts)
    span = hi - lo
    # The sensor sits inside or wrapped by a footprint: that one hides everything.
    wrapped = (span >= np.pi - 1e-6) | shapely.covers(fp_arr, shapely.Point(o))
    k = np.maximum(np.ceil(span / np.radians(10)).astype(int), 1) + 1
    k[wrapped] = 4
    j = np.arange(int(k.sum())) - np.repeat(np.cumsum(k) - k, k)
    fi = np.repeat(np.arange(m), k)
    fa = c[fi] + lo[fi] + span[fi] * j / (k[fi] - 1)
    # Far enough that the chords between far points stay outside the range.
    reach = far / np.cos(np.minimum(span / (2 * (k - 1)), 1.2))
    far_pts = o + reach[fi, None] * np.column_stack([np.cos(fa), np.sin(fa)])
    box = o + far * 1.5 * np.array([[1, 1], [-1, 1], [-1, -1], [1, -1]])
    far_pts[wrapped[fi]] = np.tile(box, (int(wrapped.sum()), 1))
    index = np.concatenate([owner, fi])
    order = np.argsort(index, kind="stable")
    pts, index = np.vstack([v, far_pts])[order], index[order]
    # a wrapped footprint's own vertices lie inside its box: harmless in the hull
    return shapely.convex_hull(shapely.multipoints(pts, indices=index))
