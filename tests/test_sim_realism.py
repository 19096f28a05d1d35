"""The crowd-realism measures (egomod.sim.realism), on hand-made MoDs with known answers."""

from __future__ import annotations

import numpy as np
import pytest

from egomod.grid import GridSpec
from egomod.mod import MapOfDynamics
from egomod.sim.dataset import window_mod
from egomod.sim.realism import (
    measures,
    perpendicular_offsets,
    perpendicular_support,
    summed_window_mod,
    zero_entropy_share,
)

GRID = GridSpec(origin=(0.0, 0.0), resolution=1.0, shape=(7, 10))


def mod_of(hist: np.ndarray) -> MapOfDynamics:
    return MapOfDynamics.from_histograms(hist, grid=GRID)


def stream(rows: range, count: float = 12.0, b: int = 0) -> np.ndarray:
    """An eastward (bin ``b``) stream over columns 1..8 of the given rows."""
    h = np.zeros((7, 10, 8))
    for i in rows:
        h[i, 1:9, b] = count
    return h


def test_a_one_cell_line_has_no_cross_flow_support_and_zero_entropy_everywhere():
    m = mod_of(stream(range(3, 4)))
    assert perpendicular_support(m) == 0.0
    assert zero_entropy_share(m) == 1.0


def test_a_five_cell_wide_stream_scores_its_exact_support():
    # Rows 1..3 have both cross-flow neighbours at 12 -> min(12, 12) = 12; rows 0 and 4 have one
    # neighbour at 12 and one at 0 -> min(6, 12) = 6. (3·12 + 2·6) / (5·12) = 0.8.
    m = mod_of(stream(range(1, 6)))
    assert perpendicular_support(m) == pytest.approx(0.8)
    # A northward stream five columns wide, by the same count, scores the same.
    h = np.zeros((7, 10, 8))
    h[0:7, 2:7, 2] = 12.0
    assert perpendicular_support(mod_of(h)) == pytest.approx((3 * 12 + 2 * 6) / (5 * 12))


def test_low_count_cells_are_not_motion_cells():
    h = stream(range(1, 6))
    h[0, :, 0] = 9.0  # a faint row next to the stream: below 10 detections
    m = mod_of(h)
    assert measures(m)["motion_cells"] == 5 * 8
    assert perpendicular_support(m) == pytest.approx((3 * 12 + 6 + min(10.5, 12)) / 60)


def test_zero_entropy_share_counts_single_bin_cells():
    h = np.zeros((7, 10, 8))
    h[0, 0, 0] = 20
    h[0, 1, 3] = 15
    h[0, 2, 5] = 12
    h[0, 3, [1, 2]] = [10, 1]  # two bins: entropy > 0
    assert zero_entropy_share(mod_of(h)) == pytest.approx(0.75)
    assert np.isnan(zero_entropy_share(mod_of(np.zeros((7, 10, 8)))))


def test_perpendicular_offsets_of_the_eight_bins():
    off = perpendicular_offsets(8)  # (d_row, d_col) at +90° from each bin centre
    assert off.tolist() == [[1, 0], [1, -1], [0, -1], [-1, -1], [-1, 0], [-1, 1], [0, 1],
                            [1, 1]]


def test_summed_window_mod_is_the_sum_of_the_clips_window_mods():
    rng = np.random.default_rng(0)
    n = 400
    det = np.column_stack([np.sort(rng.uniform(0, 40, n)), rng.uniform(0, 10, n),
                           rng.uniform(0, 7, n), rng.uniform(-np.pi, np.pi, n)])
    ends = [3.0, 4.5, 6.0, 12.25, 30.0]
    summed = summed_window_mod(det, ends, 8.0, grid=GRID)
    by_hand = sum(window_mod(det, e, e + 8.0, grid=GRID).histograms for e in ends)
    assert np.array_equal(summed.histograms, by_hand)
    assert summed.metadata["clips"] == 5
