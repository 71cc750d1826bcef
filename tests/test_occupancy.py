"""Occupancy grid and exact segment tests against brute force."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from quadopt.errors import ParameterError
from quadopt.occupancy import OccupancyGrid
from quadopt.world import World, load_world


def random_world(rng: np.random.Generator, n_blocks: int = 6, size: float = 4.0) -> World:
    blocks = []
    for _ in range(n_blocks):
        lo = rng.uniform(0, size - 0.5, 3)
        hi = lo + rng.uniform(0.05, 1.5, 3)
        blocks.append({"extents": [lo[0], hi[0], lo[1], hi[1], lo[2], hi[2]]})
    return World.from_dict({"bounds": {"extents": [0, size, 0, size * 0.75, 0, size * 0.5]}, "blocks": blocks})


def brute_force_occupancy(world: World, res: np.ndarray, margin: float, bm: float) -> np.ndarray:
    shape = np.ceil((world.bounds_upper - world.bounds_lower) / res - 1e-9).astype(int)
    occ = np.zeros(shape, dtype=bool)
    for i in range(shape[0]):
        for j in range(shape[1]):
            for k in range(shape[2]):
                lo = world.bounds_lower + np.array([i, j, k]) * res
                hi = lo + res
                inside = np.all(lo >= world.bounds_lower + bm - 1e-12) and np.all(hi <= world.bounds_upper - bm + 1e-12)
                hit = False
                for blo, bhi in zip(world.blocks_lower - margin, world.blocks_upper + margin):
                    if np.all(hi >= blo) and np.all(lo <= bhi):
                        hit = True
                        break
                occ[i, j, k] = hit or not inside
    return occ


@pytest.mark.parametrize("seed", range(5))
def test_occupancy_matches_brute_force(seed: int) -> None:
    rng = np.random.default_rng(seed)
    w = random_world(rng)
    res = np.array([0.25, 0.2, 0.3]) if seed % 2 else np.full(3, 0.25)
    g = OccupancyGrid.build(w, res, 0.15, bounds_margin=0.1)
    np.testing.assert_array_equal(g.occupied, brute_force_occupancy(w, res, 0.15, 0.1))


def test_metric_index_round_trip() -> None:
    w = World.empty([-1, 3, 0, 2, 0.5, 1.5])
    g = OccupancyGrid.build(w, [0.1, 0.2, 0.25], 0.0)
    assert g.shape == (40, 10, 4)
    idx = np.array([[0, 0, 0], [39, 9, 3], [12, 4, 2]])
    centres = g.index_to_metric(idx)
    np.testing.assert_allclose(centres[0], [-0.95, 0.1, 0.625])
    np.testing.assert_array_equal(g.metric_to_index(centres), idx)
    assert g.contains_index(np.array([[40, 0, 0], [0, 0, 0]])).tolist() == [False, True]
    assert g.is_occupied_index(np.array([[-1, 0, 0]])).tolist() == [True]


def test_bad_resolution_and_margin() -> None:
    w = World.empty([0, 1, 0, 1, 0, 1])
    for bad in (0.0, -1, [0.1, 0.1], float("nan")):
        with pytest.raises(ParameterError, match="resolution"):
            OccupancyGrid.build(w, bad, 0.1)
    with pytest.raises(ParameterError, match="margin"):
        OccupancyGrid.build(w, 0.1, -0.1)
    # counts beyond int64 (a tiny resolution on one axis, or huge bounds) are refused, not wrapped
    with pytest.raises(ParameterError, match=r"gives 1e\+300 voxels"):
        OccupancyGrid.build(w, [0.1, 0.1, 1e-298], 0.0)
    with pytest.raises(ParameterError, match="gives inf voxels"):
        OccupancyGrid.build(World.empty([0, 1, 0, 1, 0, 1e308]), 0.1, 0.0)


def _segment_box_interval(a, b, lo, hi):
    """Reference slab intersection in plain Python: (t0, t1) or None."""
    t0, t1 = 0.0, 1.0
    for ax in range(3):
        d = b[ax] - a[ax]
        if d == 0:
            if a[ax] < lo[ax] or a[ax] > hi[ax]:
                return None
            continue
        ta, tb = sorted(((lo[ax] - a[ax]) / d, (hi[ax] - a[ax]) / d))
        t0, t1 = max(t0, ta), min(t1, tb)
        if t0 > t1:
            return None
    return t0, t1


@settings(max_examples=300, deadline=None)
@given(st.lists(st.floats(-0.5, 4.5), min_size=6, max_size=6), st.integers(0, 3))
def test_segment_test_exact(coords: list[float], seed: int) -> None:
    """A colliding verdict comes with a point inside an inflated box; a free one with no sample inside."""
    w = random_world(np.random.default_rng(seed), n_blocks=4)
    g = OccupancyGrid.build(w, 0.25, 0.1, bounds_margin=0.0)
    a, b = np.array(coords[:3]), np.array(coords[3:])
    hit = bool(g.segments_in_collision(a, b))
    s = np.linspace(0, 1, 2001)[:, None]
    sampled = g.points_in_collision(a + s * (b - a)).any()
    if sampled:
        assert hit
    if hit and not g.points_in_collision(a) and not g.points_in_collision(b):
        found = False
        for lo, hi in zip(g.inflated_lower, g.inflated_upper):
            iv = _segment_box_interval(a, b, lo, hi)
            if iv is not None:
                p = a + 0.5 * (iv[0] + iv[1]) * (b - a)
                assert np.all(p >= lo - 1e-9) and np.all(p <= hi + 1e-9)
                found = True
        assert found


def test_segment_grazing_a_box_face_counts() -> None:
    w = World.from_dict({"bounds": {"extents": [0, 4, 0, 4, 0, 4]}, "blocks": [{"extents": [1, 2, 1, 2, 0, 4]}]})
    g = OccupancyGrid.build(w, 0.5, 0.0, bounds_margin=0.0)
    # along the face x = 1 (touching the closed box) and just beside it
    assert g.segments_in_collision(np.array([1.0, 0.5, 1]), np.array([1.0, 3.5, 1]))
    assert not g.segments_in_collision(np.array([0.999, 0.5, 1]), np.array([0.999, 3.5, 1]))
    # a diagonal passing exactly through the corner (1, 1)
    assert g.segments_in_collision(np.array([0.5, 1.5, 1]), np.array([1.5, 0.5, 1]))
    assert g.polyline_in_collision(np.array([[0.5, 0.5, 1], [0.5, 3.5, 1], [3.5, 3.5, 1]])) is False


@settings(max_examples=200, deadline=None)
@given(st.lists(st.floats(0.01, 3.99), min_size=6, max_size=6))
def test_supercover_matches_brute_force(coords: list[float]) -> None:
    """Every voxel whose closed box the segment touches, and no other (brute force over all voxels)."""
    w = World.empty([0, 4, 0, 4, 0, 4])
    g = OccupancyGrid.build(w, [0.5, 0.4, 1.0], 0.0)
    a, b = np.array(coords[:3]), np.array(coords[3:])
    got = {tuple(v) for v in g.segment_voxels(a, b)}
    want = set()
    for i in range(-1, g.shape[0] + 1):
        for j in range(-1, g.shape[1] + 1):
            for k in range(-1, g.shape[2] + 1):
                lo = g.origin + np.array([i, j, k]) * g.resolution
                if _segment_box_interval(a, b, lo, lo + g.resolution) is not None:
                    want.add((i, j, k))
    # floating-point ties at shared faces may add a neighbour; never miss one
    assert want <= got
    extra = got - want
    for v in extra:
        lo = g.origin + np.array(v) * g.resolution
        iv = _segment_box_interval(a, b, lo - 1e-7, lo + g.resolution + 1e-7)
        assert iv is not None, f"voxel {v} is not touched"


def test_supercover_corner_crossing() -> None:
    g = OccupancyGrid.build(World.empty([0, 3, 0, 3, 0, 1]), [1, 1, 1], 0.0)
    v = {tuple(x) for x in g.segment_voxels(np.array([0.5, 0.5, 0.5]), np.array([1.5, 1.5, 0.5]))}
    assert v == {(0, 0, 0), (1, 0, 0), (0, 1, 0), (1, 1, 0)}


def test_bounds_margin_per_face() -> None:
    w = World.empty([0, 2, 0, 2, 0, 2])
    g = OccupancyGrid.build(w, 0.25, 0.3, bounds_margin=[0, 0.3, 0.3, 0.3, 0.3, 0.3])
    assert not g.occupied[0, 4, 4] and g.occupied[-1, 4, 4] and g.occupied[4, 0, 4]
    assert not g.points_in_collision(np.array([0.0, 1.0, 1.0]))
    assert g.points_in_collision(np.array([1.0, 0.2, 1.0]))


def test_shipped_world_starts_free() -> None:
    for name in ("maze1", "maze2", "maze3", "window", "pillars", "office"):
        w = load_world(name)
        g = OccupancyGrid.build(w, w.resolution, w.margin)
        assert not g.points_in_collision(w.start) and not g.points_in_collision(w.goal), name


def test_box_index_gives_the_brute_force_answer():
    """The simulator's indexed segment test equals the slab test over every box: short and long
    segments, inside and outside the bounds, small boxes and boxes spanning many cells."""
    from quadopt.occupancy import box_index, segment_hits_boxes, segment_hits_indexed

    rng = np.random.default_rng(0)
    for n in (0, 1, 50, 5000):
        lo = rng.uniform(0, 9.5, (n, 3))
        hi = lo + rng.uniform(0, 0.5, (n, 3))
        hi[:3] = lo[:3] + 8.0  # a few boxes over many cells
        cells, geom = box_index(lo, hi, np.zeros(3), np.full(3, 10.0))
        hits = 0
        for k in range(4000):
            a = rng.uniform(-1, 11, 3)
            b = a + rng.normal(0, 0.05 if k % 2 else 3.0, 3)
            want = segment_hits_boxes(*a, *b, lo, hi)
            assert segment_hits_indexed(*a, *b, lo, hi, cells, geom) == want
            hits += want
        assert n == 0 or 0 < hits < 4000


@pytest.mark.parametrize("big", [1e17, 1e20, 1e300])
def test_a_block_reaching_far_beyond_the_bounds_still_fills_the_grid(big: float) -> None:
    # a wall whose extents do not fit int64 as voxel indices: clipped before the cast, not wrapped
    w = World.from_dict({"bounds": {"extents": [0, 4, 0, 4, 0, 2]},
                         "blocks": [{"extents": [-big, big, 1.9, 2.1, -big, big]}]})
    g = OccupancyGrid.build(w, np.full(3, 0.25), 0.1, bounds_margin=0.1)
    np.testing.assert_array_equal(g.occupied, brute_force_occupancy(w, np.full(3, 0.25), 0.1, 0.1))
    assert g.occupied[:, 7:9, :].all()  # the wall cuts the world in two
