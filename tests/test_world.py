"""World files: the shared JSON layout, every peer world, and clear errors on bad input."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest

from quadopt.errors import WorldError
from quadopt.world import World, load_world, shipped_worlds


def _write(tmp_path: Path, text: str) -> Path:
    p = tmp_path / "w.json"
    p.write_text(text)
    return p


def test_every_peer_world_loads_unchanged(peer_worlds: Path) -> None:
    files = sorted(peer_worlds.rglob("*.json"))
    assert len(files) >= 6
    for f in files:
        raw = json.loads(f.read_text())
        w = World.from_file(f)
        assert w.n_blocks == len(raw["blocks"])
        np.testing.assert_array_equal(w.extents, raw["bounds"]["extents"])
        for b, lo, hi in zip(raw["blocks"], w.blocks_lower, w.blocks_upper):
            np.testing.assert_array_equal(np.array(b["extents"])[0::2], lo)
            np.testing.assert_array_equal(np.array(b["extents"])[1::2], hi)


def test_course_world_optional_fields(peer_worlds: Path) -> None:
    w = World.from_file(peer_worlds / "course_test_world.json")
    np.testing.assert_array_equal(w.start, [0, 0, 1])
    np.testing.assert_array_equal(w.goal, [4, 0, 2])
    np.testing.assert_array_equal(w.resolution, [0.25, 0.25, 0.5])
    assert w.margin == 0.1
    assert w.extra["expected_path_length"] == 20.52  # unknown keys are kept, not interpreted
    assert w.colors[0] == (1.0, 0.0, 0.0) and w.colors[-1] is None


def test_round_trip(tmp_path: Path, peer_worlds: Path) -> None:
    for f in [peer_worlds / "course_test_world.json", *sorted((peer_worlds / "rotorpy").glob("*.json"))]:
        w = World.from_file(f)
        w.save(tmp_path / "out.json")
        w2 = World.from_file(tmp_path / "out.json")
        np.testing.assert_array_equal(w.blocks_lower, w2.blocks_lower)
        np.testing.assert_array_equal(w.blocks_upper, w2.blocks_upper)
        np.testing.assert_array_equal(w.extents, w2.extents)
        assert w.colors == w2.colors and w.margin == w2.margin


def test_shipped_worlds_load_by_name() -> None:
    names = shipped_worlds()
    assert {"maze1", "maze2", "maze3", "window", "pillars"} <= set(names)
    for n in names:
        w = load_world(n)
        assert w.name == n and w.start is not None and w.goal is not None and w.n_blocks > 0


def test_load_world_by_path(peer_worlds: Path) -> None:
    w = load_world(str(peer_worlds / "rotorpy" / "pillar.json"))
    assert w.n_blocks == 1 and w.name == "pillar"


def test_unknown_world_lists_shipped() -> None:
    with pytest.raises(WorldError, match="maze1"):
        load_world("no-such-world")


@pytest.mark.parametrize("text, field", [
    ('{"bounds": {"extents": [0, 1, 0, 1, 0, 1]}, "blocks": [', "malformed JSON at line 1"),
    ('[1, 2]', "top level"),
    ('{"blocks": []}', "'bounds' is missing"),
    ('{"bounds": {"extents": [0, 1, 0, 1, 0]}}', "'bounds.extents' must be a list of 6 numbers, got 5"),
    ('{"bounds": {"extents": [0, 1, 2, 1, 0, 1]}}', "ymin > ymax"),
    ('{"bounds": {"extents": [0, 1, 0, 1, 0, 0]}}', "zmin >= zmax"),
    ('{"bounds": {"extents": [0, NaN, 0, 1, 0, 1]}}', "must be finite"),
    ('{"bounds": {"extents": [0, Infinity, 0, 1, 0, 1]}}', "must be finite"),
    ('{"bounds": {"extents": [0, 1' + '0' * 400 + ', 0, 1, 0, 1]}}', "must be finite, got a huge integer"),
    ('{"bounds": {"extents": [-1e308, 1e308, 0, 1, 0, 1]}}', "spans more than the largest float along x"),
    ('{"bounds": {"extents": [0, 1, 0, 1, 0, 1]}, "blocks": [{"extents": [0, 1, 0, 1, 0]}]}', "'blocks[0].extents'"),
    ('{"bounds": {"extents": [0, 1, 0, 1, 0, 1]}, "blocks": [{"extents": [1, 0, 0, 1, 0, 1]}]}', "xmin > xmax"),
    ('{"bounds": {"extents": [0, 1, 0, 1, 0, 1]}, "blocks": [{"color": [1, 0, 0]}]}', "'blocks[0]'"),
    ('{"bounds": {"extents": [0, 1, 0, 1, 0, 1]}, "blocks": [{"extents": [0, 1, 0, 1, 0, 1], "color": [2, 0, 0]}]}',
     "'blocks[0].color'"),
    ('{"bounds": {"extents": [0, 1, 0, 1, 0, 1]}, "blocks": {}}', "'blocks' must be a list"),
    ('{"bounds": {"extents": [0, 1, 0, 1, 0, 1]}, "start": [0.5, 0.5, 2]}', "'start' [0.5, 0.5, 2.0] lies outside"),
    ('{"bounds": {"extents": [0, 1, 0, 1, 0, 1]}, "goal": [0.5, 0.5]}', "'goal' must be a list of 3"),
    ('{"bounds": {"extents": [0, 1, 0, 1, 0, 1]}, "goal": [0.5, "a", 0.5]}', "numbers only"),
    ('{"bounds": {"extents": [0, 1, 0, 1, 0, 1]}, "resolution": -0.1}', "'resolution' must be positive"),
    ('{"bounds": {"extents": [0, 1, 0, 1, 0, 1]}, "resolution": [0.1, 0.1]}', "'resolution' must be a list of 3"),
    ('{"bounds": {"extents": [0, 1, 0, 1, 0, 1]}, "margin": -1}', "'margin' must be >= 0"),
    ('{"bounds": {"extents": [0, 1, 0, 1, 0, 1]}, "margin": true}', "'margin' must hold numbers"),
    ('{"bounds": {"extents": [0, 4, 0, 4, 0, 4]}, "blocks": [{"extents": [1, 2, 1, 2, 1, 2]}], '
     '"start": [1.5, 1.5, 1.5]}', "inside blocks[0]"),
])
def test_bad_world_files_name_file_and_field(tmp_path: Path, text: str, field: str) -> None:
    p = _write(tmp_path, text)
    with pytest.raises(WorldError) as exc:
        World.from_file(p)
    msg = str(exc.value)
    assert str(p) in msg
    assert field in msg


def test_binary_file_and_byte_order_mark(tmp_path: Path) -> None:
    p = tmp_path / "w.json"
    p.write_bytes(b"\xff\xfe{}")
    with pytest.raises(WorldError, match=r"w\.json: world file is not a UTF-8 text file"):
        World.from_file(p)
    p.write_bytes(b"\xef\xbb\xbf" + b'{"bounds": {"extents": [0, 1, 0, 1, 0, 1]}}')  # BOM, as some editors write
    assert World.from_file(p).extents.tolist() == [0, 1, 0, 1, 0, 1]


def test_missing_file() -> None:
    with pytest.raises(WorldError, match="cannot read"):
        World.from_file("/nonexistent/world.json")


def test_clearance_signed_distance() -> None:
    w = World.from_dict({"bounds": {"extents": [0, 10, 0, 10, 0, 10]}, "blocks": [{"extents": [4, 6, 4, 6, 0, 10]}]})
    # 1 m from the block face, 3 m from the nearest bound: clearance 1
    assert w.clearance(np.array([3.0, 5.0, 5.0])) == pytest.approx(1.0)
    # diagonal to the block's vertical edge: distance sqrt(2)
    assert w.clearance(np.array([3.0, 3.0, 5.0])) == pytest.approx(np.sqrt(2))
    # inside the block, 0.5 m deep
    assert w.clearance(np.array([4.5, 5.0, 5.0])) == pytest.approx(-0.5)
    # outside the bounds
    assert w.clearance(np.array([-0.2, 5.0, 5.0])) == pytest.approx(-0.2)
    assert w.in_collision(np.array([[4.5, 5, 5], [1, 1, 1]])).tolist() == [True, False]


def test_clearance_inside_overlapping_blocks_is_the_deepest() -> None:
    """A point inside two blocks is as deep as the block it is deepest in (not the first found)."""
    w = World.from_dict({"bounds": {"extents": [0, 10, 0, 10, 0, 10]},
                         "blocks": [{"extents": [4.9, 5.5, 4, 6, 4, 6]}, {"extents": [3, 7, 3, 7, 3, 7]}]})
    assert w.clearance(np.array([5.0, 5.0, 5.0])) == pytest.approx(-2.0)
    np.testing.assert_allclose(w.clearance(np.full((100, 3), 5.0)), -2.0)


def test_clearance_equals_brute_force_whatever_the_number_of_blocks():
    """The compiled, pruned clearance is the brute-force minimum over every block and bound face
    (each block's nearest point by clipping; inside, minus the depth to the nearest face), for
    scattered points and for a path's clustered ones, in free space, inside blocks and outside
    the bounds."""
    rng = np.random.default_rng(1)
    for nb in (0, 1, 7, 300, 3000):
        lo = rng.uniform(0, 9, (nb, 3))
        hi = lo + rng.uniform(0.01, 1.5, (nb, 3))
        w = World.from_dict({"bounds": {"extents": [0, 10, 0, 10, 0, 10]},
                             "blocks": [{"extents": [a[0], b[0], a[1], b[1], a[2], b[2]]} for a, b in zip(lo, hi)]})
        walk = np.cumsum(rng.normal(0, 0.05, (1000, 3)), axis=0) + 5.0
        for pts in (rng.uniform(-0.5, 10.5, (1000, 3)), walk):
            ref = np.minimum(pts, 10 - pts).min(axis=1)
            for a, b in zip(lo, hi):
                outside = np.linalg.norm(pts - np.clip(pts, a, b), axis=1)
                depth = np.minimum(pts - a, b - pts).min(axis=1)
                ref = np.minimum(ref, np.where(depth > 0, -depth, outside))
            np.testing.assert_allclose(w.clearance(pts), ref, rtol=0, atol=1e-12)
        inside = rng.uniform(lo.min(axis=0, initial=5.0), hi.max(axis=0, initial=5.0), (64, 3)) if nb else pts[:64]
        deep = inside[w.clearance(inside) < 0]  # points inside blocks (overlapping ones among them), alone
        for p in deep[:20]:                      # and together: every point of the chunk already inside
            ref_p = min(float(np.minimum(p, 10 - p).min()),
                        min(float(-np.minimum(p - a, b - p).min()) if np.all((a < p) & (p < b))
                            else float(np.linalg.norm(p - np.clip(p, a, b))) for a, b in zip(lo, hi)))
            assert w.clearance(p) == pytest.approx(ref_p, abs=1e-12)
        if deep.size:
            ref_d = np.array([w.clearance(p) for p in deep])
            np.testing.assert_allclose(w.clearance(deep), ref_d, rtol=0, atol=1e-12)
        bad = w.clearance(np.array([[np.nan, 1.0, 1.0], [5.0, 5.0, 5.0]]))
        assert np.isnan(bad[0]) and bad[1] == w.clearance(np.array([5.0, 5, 5]))
        assert w.clearance(pts.reshape(10, 100, 3)).shape == (10, 100)


@pytest.mark.parametrize("kw, words", [
    (dict(blocks_lower=[[2, 2, 2]], blocks_upper=[[1, 1, 0]]), "block 0's lower corner [2.0, 2.0, 2.0] lies above"),
    (dict(blocks_lower=np.zeros((2, 3)), blocks_upper=np.ones((1, 3))), "2 lower and 1 upper block corners"),
    (dict(bounds_lower=[5, 0, 0]), "the bounds' lower corner [5.0, 0.0, 0.0] must lie below"),
    (dict(blocks_lower=[[0, 0, np.nan]], blocks_upper=[[1, 1, 1]]), "blocks_lower must be finite"),
    (dict(bounds_upper=[1, 2]), "bounds_upper must be 3 numbers"),
    (dict(margin=-0.1), "margin must be a number >= 0"),
    (dict(resolution=np.array([-0.1, 0.1, 0.1])), "resolution must be 3 numbers > 0"),
    (dict(start=np.array([9.0, 9.0, 9.0])), "start [9.0, 9.0, 9.0] lies outside the bounds"),
])
def test_a_world_built_directly_is_checked(kw, words) -> None:
    from quadopt.errors import WorldError
    base = dict(bounds_lower=[0, 0, 0], bounds_upper=[5, 5, 5], blocks_lower=np.zeros((0, 3)),
                blocks_upper=np.zeros((0, 3)))
    with pytest.raises(WorldError) as exc:
        World(**{**base, **kw})
    assert words in str(exc.value)
    ok = World(**{**base, "blocks_lower": [[1, 1, 1]], "blocks_upper": [[2, 2, 2]]})  # lists become arrays
    assert ok.blocks_lower.shape == (1, 3) and ok.blocks_lower.dtype == float and not ok.blocks_lower.flags.writeable


def test_a_misspelt_key_of_a_world_file_is_warned_about(caplog) -> None:
    import logging
    with caplog.at_level(logging.WARNING):
        w = World.from_dict({"bounds": {"extents": [0, 4, 0, 4, 0, 2]}, "resoluton": 0.05, "colour_scheme": "x"})
    assert w.resolution is None and w.extra == {"resoluton": 0.05, "colour_scheme": "x"}  # kept, not read
    said = [r.getMessage() for r in caplog.records]
    assert any("'resoluton' is not read (did you mean 'resolution'?)" in m for m in said)
    assert not any("colour_scheme" in m for m in said)  # another tool's key: kept quietly


def test_a_world_keeps_its_own_read_only_arrays() -> None:
    lo, hi = np.zeros(3), np.full(3, 5.0)
    w = World(bounds_lower=lo, bounds_upper=hi, blocks_lower=np.zeros((0, 3)), blocks_upper=np.zeros((0, 3)))
    lo[0] = 9.0  # the caller's array: changing it does not change the checked world
    assert w.bounds_lower[0] == 0.0 and not w.bounds_lower.flags.writeable


def test_a_folder_a_device_and_a_key_given_twice_are_named_as_such(tmp_path, monkeypatch) -> None:
    import json
    import os
    import threading

    from quadopt.errors import WorldError
    from quadopt.world import load_world

    (tmp_path / "d.json").mkdir()
    with pytest.raises(WorldError, match="is a folder, not a world file"):
        load_world(tmp_path / "d.json")
    from quadopt.errors import ResourceLimitError

    monkeypatch.setenv("QUADOPT_MEMORY_LIMIT_GB", "0.01")  # an endless device is read up to the limit
    with pytest.raises(ResourceLimitError, match="reading /dev/zero"):
        load_world("/dev/zero")
    fifo = tmp_path / "pipe"
    os.mkfifo(fifo)  # a pipe, as <(quadopt ...) gives: read, not refused
    writer = threading.Thread(target=lambda: fifo.write_text(json.dumps(load_world("maze1").to_dict())))
    writer.start()
    assert load_world(fifo).n_blocks == load_world("maze1").n_blocks
    writer.join()
    dup = tmp_path / "dup.json"
    dup.write_text('{"bounds": {"extents": [0, 5, 0, 5, 0, 3]}, "bounds": {"extents": [0, 1, 0, 1, 0, 1]}}')
    with pytest.raises(WorldError, match="holds the key 'bounds' twice"):
        load_world(dup)
