import json

import numpy as np
import pytest

from egomod.errors import EgoModError, GridError
from egomod.grid import GridSpec


def test_cell_bounds_follow_the_convention():
    g = GridSpec(origin=(1.0, -2.0), resolution=0.5, shape=(3, 4))
    # Cell (i, j) covers x in [x0 + j r, x0 + (j+1) r), y in [y0 + i r, ...): row 0 = lowest y.
    i, j = g.world_to_cell([1.0, 1.49, 1.5, 2.99], [-2.0, -1.51, -1.5, -0.51])
    assert i.tolist() == [0, 0, 1, 2]
    assert j.tolist() == [0, 0, 1, 3]
    x, y = g.cell_to_world(2, 3)
    assert (float(x), float(y)) == (2.75, -0.75)
    assert g.bounds == (1.0, -2.0, 3.0, -0.5)
    assert g.extent == (1.0, 3.0, -2.0, -0.5)


def test_world_cell_round_trip_on_every_centre():
    g = GridSpec(origin=(-3.3, 7.1), resolution=0.3, shape=(17, 23))
    X, Y = g.cell_centers()
    i, j = g.world_to_cell(X, Y)
    ii, jj = np.meshgrid(np.arange(17), np.arange(23), indexing="ij")
    assert np.array_equal(i, ii) and np.array_equal(j, jj)


def test_in_bounds_and_contains():
    g = GridSpec(origin=(0, 0), resolution=1.0, shape=(2, 3))
    assert g.in_bounds([0, 1, 2, -1, 0], [0, 2, 0, 0, 3]).tolist() == [True, True, False, False,
                                                                       False]
    # The far edges are open; NaN is simply not contained.
    got = g.contains([0.0, 2.999, 3.0, -1e-9, np.nan], [0.0, 1.999, 0.0, 0.0, 0.0])
    assert got.tolist() == [True, True, False, False, False]


def test_equality_hash_and_types_are_normalised():
    a = GridSpec(origin=(0, 0), resolution=1, shape=(2, 3))
    b = GridSpec(origin=(0.0, 0.0), resolution=1.0, shape=(np.int64(2), 3))
    assert a == b and hash(a) == hash(b)
    assert a != GridSpec(origin=(0, 0), resolution=1, shape=(3, 2))


def test_json_round_trip():
    g = GridSpec(origin=(-15.1, -25.0), resolution=0.03, shape=(1674, 1006))
    assert GridSpec.from_json(g.to_json()) == g
    assert json.loads(g.to_json()) == {"origin": [-15.1, -25.0], "resolution": 0.03,
                                       "shape": [1674, 1006]}


def test_from_bounds_rounds_up_without_float_noise():
    g = GridSpec.from_bounds(0.0, 0.0, 3.0, 1.0, 0.3)
    assert g.shape == (4, 10)  # 1.0/0.3 = 3.33 -> 4 rows; 3.0/0.3 = 10 cols, not 11
    g = GridSpec.from_bounds(0.0, 0.0, 3.01, 0.3, 0.3)
    assert g.shape == (1, 11)


@pytest.mark.parametrize(
    "kwargs, word",
    [
        (dict(origin=(0, 0), resolution=0.0, shape=(2, 2)), "resolution"),
        (dict(origin=(0, 0), resolution=-1, shape=(2, 2)), "resolution"),
        (dict(origin=(0, 0), resolution=float("nan"), shape=(2, 2)), "resolution"),
        (dict(origin=(0, float("inf")), resolution=1, shape=(2, 2)), "origin"),
        (dict(origin=(0, 0), resolution=1, shape=(0, 2)), "rows"),
        (dict(origin=(0, 0), resolution=1, shape=(2, 2.5)), "cols"),
        (dict(origin=(0, 0), resolution=1, shape=(2,)), "shape"),
    ],
)
def test_bad_grids_name_the_value(kwargs, word):
    with pytest.raises(GridError, match=word) as info:
        GridSpec(**kwargs)
    assert isinstance(info.value, EgoModError) and isinstance(info.value, ValueError)


def test_world_to_cell_rejects_non_finite():
    g = GridSpec(origin=(0, 0), resolution=1, shape=(2, 2))
    with pytest.raises(GridError, match="non-finite"):
        g.world_to_cell([np.nan], [0.0])


def test_from_dict_rejects_unknown_and_missing_keys():
    with pytest.raises(GridError, match="missing"):
        GridSpec.from_dict({"origin": [0, 0], "resolution": 1})
    with pytest.raises(GridError, match="unknown"):
        GridSpec.from_dict({"origin": [0, 0], "resolution": 1, "shape": [1, 1], "yaw": 0})
