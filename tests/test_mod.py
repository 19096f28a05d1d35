import math
from pathlib import Path

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from egomod.errors import (
    EgoModError,
    GridError,
    InvalidArgumentError,
    ModFormatError,
    TrajectoryFormatError,
)
from egomod.grid import GridSpec
from egomod.mod import (
    MapOfDynamics,
    bin_centers,
    direction_bins,
    read_trajectories,
    write_trajectories_csv,
)

ETHUCY = Path(__file__).resolve().parents[1] / "data" / "ethucy"  # shipped, data/README.md
G22 = GridSpec(origin=(0.0, 0.0), resolution=1.0, shape=(2, 2))
Q = math.pi / 4  # bin width for B = 8


# ------------------------------------------------------------------ hand-computed 2x2 cases
def test_hand_computed_histograms_flow_direction_entropy():
    # cell (0,0): two east, one north -> h = [2, 0, 1, 0, ...]
    # cell (1,1): one west, one south -> tie between bins 4 and 6 -> lowest bin (4, west)
    # cell (0,1): four north-east (bin 1), a perfectly coherent cell
    # cell (1,0): nothing -> unobserved
    x = [0.2, 0.7, 0.5, 1.5, 1.5, 1.1, 1.2, 1.3, 1.9]
    y = [0.2, 0.3, 0.5, 1.5, 1.5, 0.1, 0.2, 0.3, 0.9]
    a = [0.0, 0.1, math.pi / 2, math.pi, -math.pi / 2, Q, Q, Q - 0.2, Q + 0.2]
    m = MapOfDynamics.from_detections(x, y, a, grid=G22)
    assert m.histograms[0, 0].tolist() == [2, 0, 1, 0, 0, 0, 0, 0]
    assert m.histograms[1, 1].tolist() == [0, 0, 0, 0, 1, 0, 1, 0]
    assert m.histograms[0, 1].tolist() == [0, 4, 0, 0, 0, 0, 0, 0]
    assert m.flow.tolist() == [[3, 4], [0, 2]]
    assert m.valid.tolist() == [[True, True], [False, True]]
    np.testing.assert_allclose(m.direction[0, 0], [1, 0], atol=1e-15)
    np.testing.assert_allclose(m.direction[1, 1], [-1, 0], atol=1e-15)  # tie -> bin 4
    np.testing.assert_allclose(m.direction[0, 1], [math.sqrt(0.5)] * 2)
    assert m.direction[1, 0].tolist() == [0.0, 0.0]  # unobserved: no direction
    e00 = -(2 / 3 * math.log(2 / 3) + 1 / 3 * math.log(1 / 3))
    np.testing.assert_allclose(m.entropy, [[e00, 0.0], [0.0, math.log(2)]], atol=1e-9)
    assert m.metadata["n_detections"] == 9


def test_weights_sum_into_the_histogram():
    m = MapOfDynamics.from_detections([0.5, 0.5], [0.5, 0.5], [0.0, math.pi], grid=G22,
                                      weights=[0.25, 2.0])
    assert m.histograms[0, 0, 0] == 0.25 and m.histograms[0, 0, 4] == 2.0
    assert m.flow[0, 0] == 2.25
    np.testing.assert_allclose(m.direction[0, 0], [-1, 0], atol=1e-15)


def test_dropped_detections_are_counted():
    m = MapOfDynamics.from_detections(
        [0.5, np.nan, 5.0, -0.1, 1.5, 0.5], [0.5, 0.5, 0.5, 0.5, 1.5, np.inf],
        [0.0, 0.0, 0.0, 0.0, np.nan, 0.0], grid=G22)
    assert m.metadata["n_detections"] == 1
    assert m.metadata["n_dropped_nonfinite"] == 3
    assert m.metadata["n_dropped_offgrid"] == 2
    assert m.flow.sum() == 1


# ------------------------------------------------------------------ bins
def test_bin_edges_and_wraparound():
    # bin b covers [b·2π/B − π/B, b·2π/B + π/B): a boundary belongs to the upper bin
    assert direction_bins([math.pi / 8]).tolist() == [1]
    assert direction_bins([math.pi / 8 - 1e-12, math.pi / 8 + 1e-12]).tolist() == [0, 1]
    assert direction_bins([-math.pi / 8]).tolist() == [0]  # lower edge of bin 0 is inside
    assert direction_bins([-math.pi / 8 - 1e-12]).tolist() == [7]
    # -π and π are the same direction, and the same bin (west, bin 4)
    assert direction_bins([-math.pi, math.pi]).tolist() == [4, 4]
    assert direction_bins([2 * math.pi - 1e-12, -1e-15, 4 * math.pi]).tolist() == [0, 0, 0]
    assert direction_bins([0.0, math.pi / 2, math.pi, 3 * math.pi / 2]).tolist() == [0, 2, 4, 6]
    # bins = 2: east half vs west half, boundaries at ±π/2
    assert direction_bins([math.pi / 2, -math.pi / 2, 0.1], bins=2).tolist() == [1, 0, 0]
    np.testing.assert_allclose(bin_centers(4), [0, math.pi / 2, math.pi, 3 * math.pi / 2])


@pytest.mark.parametrize("bins", [1, 0, -3, 2.5, True])
def test_bad_bins(bins):
    with pytest.raises(InvalidArgumentError, match="bins"):
        MapOfDynamics.from_detections([0.5], [0.5], [0.0], grid=G22, bins=bins)


# ------------------------------------------------------------------ properties
coords = st.floats(-1.0, 5.0, allow_nan=False)
angles = st.floats(-10.0, 10.0, allow_nan=False)


@settings(max_examples=60, deadline=None)
@given(st.lists(st.tuples(coords, coords, angles), min_size=0, max_size=60),
       st.integers(2, 12))
def test_flow_totals_and_entropy_bounds(dets, bins):
    g = GridSpec(origin=(0.0, 0.0), resolution=0.7, shape=(4, 5))
    x, y, a = (np.array([d[k] for d in dets], dtype=float) for k in range(3))
    m = MapOfDynamics.from_detections(x, y, a, grid=g, bins=bins)
    kept = int(np.count_nonzero(g.contains(x, y))) if dets else 0
    assert m.flow.sum() == kept == m.metadata["n_detections"]
    assert m.metadata["n_dropped_offgrid"] == len(dets) - kept
    assert np.all(m.entropy >= 0) and np.all(m.entropy <= math.log(bins) + 1e-12)
    assert np.array_equal(m.valid, m.flow > 0)
    np.testing.assert_allclose(np.linalg.norm(m.direction, axis=-1), m.valid.astype(float))


@settings(max_examples=60, deadline=None)
@given(st.lists(st.tuples(st.floats(0, 1.99), st.floats(0, 1.99), st.integers(0, 7)),
                min_size=1, max_size=40))
def test_rotating_every_alpha_by_one_bin_shifts_every_dominant_bin(dets):
    # Angles at bin centres (plus a little jitter) so that the rotation is exact.
    x = np.array([d[0] for d in dets])
    y = np.array([d[1] for d in dets])
    a = np.array([d[2] for d in dets]) * Q + 0.05
    m0 = MapOfDynamics.from_detections(x, y, a, grid=G22)
    m1 = MapOfDynamics.from_detections(x, y, a + Q, grid=G22)
    d0 = np.argmax(m0.histograms, axis=-1)
    d1 = np.argmax(np.roll(m1.histograms, -1, axis=-1), axis=-1)
    # same histograms up to a roll, so same dominant bins modulo the roll ...
    assert np.array_equal(np.roll(m1.histograms, -1, axis=-1), m0.histograms)
    assert np.array_equal(d0, d1)
    # ... and the direction vectors rotate by exactly one bin where there is no tie
    ang0 = np.arctan2(m0.direction[..., 1], m0.direction[..., 0])
    ang1 = np.arctan2(m1.direction[..., 1], m1.direction[..., 0])
    h = m0.histograms
    no_tie = m0.valid & ((h == h.max(axis=-1, keepdims=True)).sum(axis=-1) == 1)
    diff = np.mod(ang1 - ang0, 2 * math.pi)[no_tie]
    np.testing.assert_allclose(diff, Q, atol=1e-9)
    np.testing.assert_allclose(m1.entropy, m0.entropy, atol=1e-12)


# ------------------------------------------------------------------ trajectories
def test_from_trajectories_by_hand():
    g = GridSpec(origin=(0.0, 0.0), resolution=1.0, shape=(2, 3))
    tracks = np.array([
        # id 7 walks east then north, given out of time order on purpose
        [0.2, 7, 1.5, 0.5],
        [0.0, 7, 0.5, 0.5],
        [0.4, 7, 1.5, 1.5],
        [0.6, 7, 1.505, 1.5],  # 5 mm step: static, no direction
        # id 3 walks west in row 1
        [0.0, 3, 2.5, 1.5],
        [0.4, 3, 1.6, 1.5],
    ])
    m = MapOfDynamics.from_trajectories(tracks, grid=g, min_displacement=0.02)
    assert m.histograms[0, 1].tolist() == [1, 0, 0, 0, 0, 0, 0, 0]  # east, at (1.5, 0.5)
    assert m.histograms[1, 1].tolist() == [0, 0, 1, 0, 1, 0, 0, 0]  # north (id 7), west (id 3)
    assert m.flow.sum() == 3
    assert m.metadata["n_dropped_static"] == 1
    assert m.metadata["time_window"] == [0.0, 0.6]
    m0 = MapOfDynamics.from_trajectories(tracks, grid=g, min_displacement=0.0)
    assert m0.flow.sum() == 4


def test_from_trajectories_rejects_bad_shapes_and_thresholds():
    with pytest.raises(InvalidArgumentError, match="shape"):
        MapOfDynamics.from_trajectories(np.zeros((3, 3)), grid=G22)
    with pytest.raises(InvalidArgumentError, match="min_displacement"):
        MapOfDynamics.from_trajectories(np.zeros((3, 4)), grid=G22, min_displacement=-1)


@pytest.mark.parametrize("name, rows, ids", [
    ("students003_train.txt", 15641, 364),
    ("biwi_eth.txt", 5492, 360),
    ("crowds_zara01_train.txt", 4307, 125),
])
def test_ethucy_files_load(name, rows, ids):
    tr = read_trajectories(ETHUCY / name)
    assert tr.shape == (rows, 4)
    assert len(np.unique(tr[:, 1])) == ids
    # frames step by 10 at 25 fps: consecutive samples of one person are 0.4 s apart
    one = tr[tr[:, 1] == tr[0, 1]]
    np.testing.assert_allclose(np.diff(np.sort(one[:, 0])), 0.4, atol=1e-9)


def test_four_column_and_csv_forms(tmp_path):
    five = (ETHUCY / "students003_train.txt").read_text().splitlines()[:50]
    four = ["\t".join(ln.split("\t")[i] for i in (0, 1, 3, 4)) for ln in five]
    (tmp_path / "four.txt").write_text("\n".join(four) + "\n")
    (tmp_path / "five.txt").write_text("\n".join(five) + "\n")
    a = read_trajectories(tmp_path / "four.txt")
    b = read_trajectories(tmp_path / "five.txt")
    assert np.array_equal(a, b) and a.shape == (50, 4)
    write_trajectories_csv(tmp_path / "t.csv", a)
    np.testing.assert_allclose(read_trajectories(tmp_path / "t.csv"), a, rtol=1e-5)
    (tmp_path / "extra.csv").write_text("id,x,y,t,vx\n1,2.0,3.0,0.5,9\n")
    assert read_trajectories(tmp_path / "extra.csv").tolist() == [[0.5, 1, 2.0, 3.0]]


@pytest.mark.parametrize("text, word", [
    ("1 2 3\n", "3"),
    ("1 2 3 4\n1 2 3 4 5\n", "bad.txt:2: expected 4 columns"),
    ("1 2 x 4\n", "not a number"),
    ("t,id,x\n0,1,2\n", "lacks"),
    ("", "empty"),
])
def test_bad_trajectory_files(tmp_path, text, word):
    p = tmp_path / "bad.txt"
    p.write_text(text)
    with pytest.raises(TrajectoryFormatError, match=word) as info:
        read_trajectories(p)
    assert "bad.txt" in str(info.value)


# ------------------------------------------------------------------ save / load
def _random_mod(seed=0, grid=G22):
    rng = np.random.default_rng(seed)
    n = 200
    return MapOfDynamics.from_detections(
        rng.uniform(0, 2, n), rng.uniform(0, 2, n), rng.uniform(-4, 4, n), grid=grid,
        metadata={"horizon_s": 10.0})


def test_save_load_round_trip(tmp_path):
    m = _random_mod()
    m.save(tmp_path / "m.npz")
    r = MapOfDynamics.load(tmp_path / "m.npz")
    assert r.grid == m.grid and r.bins == m.bins
    for name in ("histograms", "flow", "direction", "entropy", "valid"):
        assert np.array_equal(getattr(r, name), getattr(m, name))
    assert r.metadata == m.metadata
    assert not list(tmp_path.glob(".*tmp"))  # no temp file left behind
    p = MapOfDynamics.from_maps(grid=G22, flow=m.flow, direction=m.direction,
                                entropy=m.entropy)
    p.save(tmp_path / "p.npz")
    q = MapOfDynamics.load(tmp_path / "p.npz")
    assert q.histograms is None and np.array_equal(q.flow, m.flow)


def test_load_rejects_bad_files(tmp_path):
    m = _random_mod()
    m.save(tmp_path / "m.npz")
    with np.load(tmp_path / "m.npz") as z:
        arrays = {k: z[k] for k in z.files}
    import json
    header = json.loads(str(arrays["header"]))
    header["version"] = 99
    np.savez(tmp_path / "v.npz", **{**arrays, "header": np.array(json.dumps(header))})
    with pytest.raises(ModFormatError, match="version 99"):
        MapOfDynamics.load(tmp_path / "v.npz")
    np.savez(tmp_path / "a.npz", **{k: v for k, v in arrays.items() if k != "entropy"})
    with pytest.raises(ModFormatError, match="entropy"):
        MapOfDynamics.load(tmp_path / "a.npz")
    data = (tmp_path / "m.npz").read_bytes()
    (tmp_path / "t.npz").write_bytes(data[: len(data) // 2])
    with pytest.raises(ModFormatError, match="t.npz"):
        MapOfDynamics.load(tmp_path / "t.npz")
    with pytest.raises(ModFormatError, match="no such"):
        MapOfDynamics.load(tmp_path / "missing.npz")


def test_a_failed_save_keeps_the_old_file(tmp_path, monkeypatch):
    m = _random_mod()
    m.save(tmp_path / "m.npz")
    before = (tmp_path / "m.npz").read_bytes()

    def boom(*args, **kwargs):
        raise RuntimeError("disk full")

    monkeypatch.setattr(np, "savez_compressed", boom)
    with pytest.raises(RuntimeError):
        _random_mod(seed=1).save(tmp_path / "m.npz")
    assert (tmp_path / "m.npz").read_bytes() == before
    assert sorted(p.name for p in tmp_path.iterdir()) == ["m.npz"]


# ------------------------------------------------------------------ operations
def test_sum_of_two_mods():
    a, b = _random_mod(1), _random_mod(2)
    s = a + b
    assert np.array_equal(s.histograms, a.histograms + b.histograms)
    assert s.metadata["n_detections"] == 400
    g2 = GridSpec(origin=(0.0, 0.0), resolution=0.5, shape=(2, 2))
    with pytest.raises(GridError, match="differ"):
        a + MapOfDynamics.from_detections([0.1], [0.1], [0.0], grid=g2)


def test_mask_crops_to_a_field_of_view():
    m = _random_mod()
    mask = np.array([[True, False], [False, True]])
    c = m.masked(mask)
    assert np.array_equal(c.flow, np.where(mask, m.flow, 0))
    assert not c.valid[0, 1] and not c.valid[1, 0]
    with pytest.raises(InvalidArgumentError, match="mask"):
        m.masked(np.ones((3, 3), dtype=bool))


def test_resample_coarser_conserves_counts_exactly():
    g = GridSpec(origin=(0.0, 0.0), resolution=0.5, shape=(4, 4))
    m = _random_mod(3, grid=g)
    coarse = GridSpec(origin=(0.0, 0.0), resolution=1.0, shape=(2, 2))
    r = m.resample(coarse)
    # aligned 2x2 blocks: the coarse histogram is the block sum
    want = m.histograms.reshape(2, 2, 2, 2, 8).sum(axis=(1, 3))
    np.testing.assert_allclose(r.histograms, want, atol=1e-12)
    # and it equals building the coarse MoD from the same detections directly
    rng = np.random.default_rng(3)
    x, y, a = rng.uniform(0, 2, 200), rng.uniform(0, 2, 200), rng.uniform(-4, 4, 200)
    direct = MapOfDynamics.from_detections(x, y, a, grid=coarse)
    np.testing.assert_allclose(r.histograms, direct.histograms, atol=1e-12)


def test_resample_finer_and_shifted():
    m = _random_mod(4)
    fine = GridSpec(origin=(0.0, 0.0), resolution=0.5, shape=(4, 4))
    r = m.resample(fine)
    np.testing.assert_allclose(r.flow.sum(), m.flow.sum())
    np.testing.assert_allclose(r.flow[:2, :2], m.flow[0, 0] / 4)  # spread over 4 sub-cells
    assert np.array_equal(r.direction[0, 0], m.direction[0, 0])
    half = GridSpec(origin=(0.5, 0.0), resolution=1.0, shape=(2, 2))  # half off to the right
    h = m.resample(half)
    np.testing.assert_allclose(h.flow[:, 0], (m.flow[:, 0] + m.flow[:, 1]) / 2)
    np.testing.assert_allclose(h.flow[:, 1], m.flow[:, 1] / 2)
    # a prediction-style MoD (no histograms) resamples too
    p = MapOfDynamics.from_maps(grid=G22, flow=m.flow, direction=m.direction, entropy=m.entropy)
    pr = p.resample(fine)
    np.testing.assert_allclose(pr.entropy[:2, :2], m.entropy[0, 0])
    np.testing.assert_allclose(pr.direction[2:, 2:], np.broadcast_to(m.direction[1, 1], (2, 2, 2)))


def test_bad_inputs_raise_the_package_error():
    with pytest.raises(InvalidArgumentError, match="same length"):
        MapOfDynamics.from_detections([0.0, 1.0], [0.0], [0.0], grid=G22)
    with pytest.raises(InvalidArgumentError, match=r"shape \(2, 2\)"):
        MapOfDynamics.from_maps(grid=G22, flow=np.zeros((3, 2)), direction=np.zeros((2, 2, 2)),
                                entropy=np.zeros((2, 2)))
    with pytest.raises(InvalidArgumentError, match="NaN"):
        MapOfDynamics.from_maps(grid=G22, flow=np.full((2, 2), np.nan),
                                direction=np.zeros((2, 2, 2)), entropy=np.zeros((2, 2)))
    with pytest.raises(EgoModError, match="histograms"):
        MapOfDynamics.from_histograms(-np.ones((2, 2, 8)), grid=G22)
