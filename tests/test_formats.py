"""External MoD formats (egomod.formats): readers, writers, registration, the mixture on a MoD.

Every number is computed by hand in the comment next to it.
"""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pytest

from egomod import cli as egomod_cli
from egomod.errors import ImportFormatError, InvalidArgumentError, ModFormatError
from egomod.formats import (
    CliffMap,
    HistogramTable,
    IntensityMap,
    cliff_to_mod,
    histograms_to_mod,
    mod_grid_for_map,
    read_cliff,
    read_histogram_csv,
    read_intensity,
    write_cliff,
    write_histogram_csv,
    write_intensity,
)
from egomod.formats.registration import alignment_offset, intensity_on
from egomod.grid import GridSpec
from egomod.mixture import Mixture, wrapped_normal_bins
from egomod.mod import MapOfDynamics

REPO = Path(__file__).resolve().parents[1]
EXAMPLES = REPO / "data" / "examples"
PHI1 = math.erf(1 / math.sqrt(2))  # Φ(1) − Φ(−1) = 0.682689…

CLIFF_XML = """<?xml version="1.0" encoding="utf-8"?>
<map version="0.1">
  <parameters>
    <x_min>0.5</x_min><x_max>1.5</x_max><y_min>0.5</y_min><y_max>0.5</y_max>
    <step>1</step><radious>0.5</radious><wind>0</wind>
  </parameters>
  <locations>
    <location>
      <id>7</id><p>0.5</p><q>0.25</q>
      <pose><x>0.5</x><y>0.5</y></pose>
      <distribution>
        <Cluster>-1</Cluster>
        <P>0.6</P>
        <M><th>0</th><r>1.2</r></M>
        <Cov><e_11>{var}</e_11><e_12>0.01</e_12><e_21>0.01</e_21><e_22>0.04</e_22></Cov>
      </distribution>
    </location>
    <location>
      <id>8</id><p></p><q></q>
      <pose><x>1.5</x><y>0.5</y></pose>
    </location>
  </locations>
</map>
""".replace("{var}", repr((math.pi / 8) ** 2))


def write(tmp_path: Path, name: str, text: str) -> Path:
    p = tmp_path / name
    p.write_text(text)
    return p


# ---------------------------------------------------------------------- wrapped normal bins
def test_bin_integral_of_a_wrapped_normal_by_hand():
    # σ = π/8 = half a bin: bin 0 holds ±1σ = 0.682689, bins 1 and 7 the next 2σ each side
    p = wrapped_normal_bins(0.0, (math.pi / 8) ** 2, 8)
    assert p[0] == pytest.approx(PHI1, abs=1e-12)
    phi = math.erf(3 / math.sqrt(2)) / 2 - math.erf(1 / math.sqrt(2)) / 2  # Φ(3) − Φ(1)
    assert p[1] == pytest.approx(phi, abs=1e-12) and p[7] == pytest.approx(phi, abs=1e-12)
    # a mean on the 0/1 boundary splits evenly; a huge spread is uniform; mass is 1
    q = wrapped_normal_bins(math.pi / 8, 0.01, 8)
    assert q[0] == pytest.approx(0.5, abs=1e-12) and q[1] == pytest.approx(0.5, abs=1e-12)
    u = wrapped_normal_bins(2.0, 400.0, 8)
    np.testing.assert_allclose(u, 1 / 8, atol=1e-9)
    assert wrapped_normal_bins(-3.0, 2.0, 8).sum() == pytest.approx(1.0, abs=1e-12)
    # the wrap: mean 2π − π/8 is the 7/0 boundary
    w = wrapped_normal_bins(2 * math.pi - math.pi / 8, 0.01, 8)
    assert w[7] == pytest.approx(0.5, abs=1e-12) and w[0] == pytest.approx(0.5, abs=1e-12)


# ---------------------------------------------------------------------- CLiFF-map
def test_cliff_reader_on_a_hand_written_file(tmp_path):
    cm = read_cliff(write(tmp_path, "c.xml", CLIFF_XML))
    mx = cm.mixture
    assert cm.parameters == {"x_min": 0.5, "x_max": 1.5, "y_min": 0.5, "y_max": 0.5,
                             "step": 1.0, "radious": 0.5, "wind": 0.0}
    assert mx.ids.tolist() == [7, 8] and mx.xy.tolist() == [[0.5, 0.5], [1.5, 0.5]]
    assert mx.p.tolist() == [0.5, 1.0] and mx.q.tolist() == [0.25, 0.0]  # empty: p 1, q 0
    assert mx.weight.tolist() == [[0.6], [0.0]] and mx.speed[0, 0] == 1.2
    np.testing.assert_array_equal(mx.cov[0, 0], [[(math.pi / 8) ** 2, 0.01], [0.01, 0.04]])


def test_cliff_round_trip(tmp_path):
    cm = read_cliff(write(tmp_path, "c.xml", CLIFF_XML))
    back = read_cliff(write_cliff(tmp_path / "again.xml", cm))
    for name in ("ids", "xy", "p", "q", "weight", "heading", "speed", "cov"):
        np.testing.assert_array_equal(getattr(back.mixture, name), getattr(cm.mixture, name))
    assert back.parameters == cm.parameters


def test_cliff_histogram_is_p_times_weight_times_bin_integral_times_intensity(tmp_path):
    cm = read_cliff(write(tmp_path, "c.xml", CLIFF_XML))
    grid = GridSpec(origin=(0.0, 0.0), resolution=1.0, shape=(1, 2))
    imap = IntensityMap(grid=grid, values=np.array([[2.0, 3.0]]))
    mod = cliff_to_mod(cm, grid, intensity=imap)
    # cell (0, 0) ← location 7: 2 · 0.5 · 0.6 · 0.682689 in bin 0; cell (0, 1) ← 8: no motion
    assert mod.histograms[0, 0, 0] == pytest.approx(2 * 0.5 * 0.6 * PHI1, rel=1e-12)
    assert mod.flow[0, 0] == pytest.approx(2 * 0.5 * 0.6, rel=1e-12)
    assert not mod.valid[0, 1]
    assert mod.mixture.cell_location.tolist() == [[0, 1]]
    # the mixture travels with the MoD through save/load
    back = MapOfDynamics.load(mod.save(tmp_path / "m.npz"))
    np.testing.assert_array_equal(back.mixture.cov, mod.mixture.cov)
    np.testing.assert_array_equal(back.histograms, mod.histograms)


def test_points_are_sampled_by_the_nearest_location_not_averaged(tmp_path):
    cm = read_cliff(write(tmp_path, "c.xml", CLIFF_XML))
    grid = GridSpec(origin=(0.0, 0.0), resolution=0.5, shape=(2, 4))
    mod = cliff_to_mod(cm, grid)
    # centres x 0.25, 0.75 → location 7 (x 0.5); 1.25, 1.75 → location 8; step 1 m
    assert mod.mixture.cell_location.tolist() == [[0, 0, 1, 1], [0, 0, 1, 1]]
    np.testing.assert_allclose(mod.flow[:, :2], 0.5 * 0.6)


def test_heading_resultant_and_mixture_upstream_cost_by_hand(tmp_path):
    from flowplan.costmap import MOVE_ANGLES, Costmap, CostWeights

    cm = read_cliff(write(tmp_path, "c.xml", CLIFF_XML))
    grid = GridSpec(origin=(0.0, 0.0), resolution=1.0, shape=(1, 2))
    mod = cliff_to_mod(cm, grid)
    v = mod.mixture.heading_resultant()
    damp = math.exp(-0.5 * (math.pi / 8) ** 2)  # e^{−σ²/2} = 0.9259…
    np.testing.assert_allclose(v[0, 0], [damp, 0.0], atol=1e-12)
    np.testing.assert_allclose(v[0, 1], [0.0, 0.0])
    w = CostWeights(w_flow=0.0, w_up=2.0, w_ent=0.0, upstream="mixture", flow_percentile=100,
                    flow_inflation=0.0)
    costmap = Costmap.from_occupancy(np.zeros((1, 2), bool), resolution=1.0, mod=mod, weights=w)
    # m(α) = 1 + w_up·f̂·(1 − v·(cos α, sin α))/2 with f̂ = 1
    want = [1 + (1 - damp * math.cos(a)) for a in MOVE_ANGLES]
    np.testing.assert_allclose(costmap.multipliers[0, 0], want, atol=1e-12)
    # a MoD without its mixture cannot give that cost
    plain = MapOfDynamics.from_histograms(mod.histograms, grid=grid)
    with pytest.raises(ValueError, match="mixture"):
        Costmap.from_occupancy(np.zeros((1, 2), bool), resolution=1.0, mod=plain, weights=w)


@pytest.mark.parametrize("edit, match", [
    (lambda t: t.replace("<P>0.6</P>", "<P>-0.6</P>"), "location id 7: component 0 has weight"),
    (lambda t: t.replace("<e_22>0.04</e_22>", "<e_22>-0.04</e_22>"), "not positive definite"),
    (lambda t: t.replace("<e_21>0.01</e_21>", "<e_21>0.5</e_21>"), "not symmetric"),
    (lambda t: t.replace("</locations>", ""), "not well-formed XML"),
    (lambda t: t.replace("<th>0</th>", "<th>east</th>"), "<th> is 'east', not a number"),
    (lambda t: t.replace("<p>0.5</p>", "<p>1.5</p>"), "p = 1.5 is outside"),
    (lambda t: t.replace("<id>8</id>", "<id>7</id>"), "location id 7 appears twice"),
    (lambda t: t.replace("<x>1.5</x>", "<x>9</x>"), "outside the file's own bounds"),
    (lambda t: t.replace('<?xml version="1.0" encoding="utf-8"?>',
                         '<?xml version="1.0"?><!DOCTYPE map [<!ENTITY a "b">]>'), "DOCTYPE"),
])
def test_bad_cliff_files_give_one_line(tmp_path, edit, match):
    with pytest.raises(ImportFormatError, match=match) as exc:
        read_cliff(write(tmp_path, "bad.xml", edit(CLIFF_XML)))
    assert "\n" not in str(exc.value) and "bad.xml" in str(exc.value)


def test_location_outside_the_map_is_refused(tmp_path):
    cm = read_cliff(write(tmp_path, "c.xml", CLIFF_XML))
    grid = GridSpec(origin=(0.0, 0.0), resolution=1.0, shape=(1, 1))  # x [0, 1]: 1.5 is out
    with pytest.raises(ImportFormatError, match=r"location id 8 at \(1.5, 0.5\) m is outside"):
        cliff_to_mod(cm, grid)


def test_mixture_validation():
    mx = CliffMap.from_components([(1, 0.0, 0.0, 1.0, 0.0, [(1.0, 0.0, 1.0, (1, 0, 0, 1))])])
    assert mx.mixture.n_components == 1
    with pytest.raises(InvalidArgumentError, match="positive definite"):
        CliffMap.from_components([(1, 0.0, 0.0, 1.0, 0.0, [(1.0, 0.0, 1.0, (1, 2, 2, 1))])])
    with pytest.raises(InvalidArgumentError, match="cell_location"):
        Mixture(cell_location=np.array([[3]]), **{
            k: getattr(mx.mixture, k) for k in ("weight", "heading", "speed", "cov", "p", "q",
                                                "xy", "ids")})


def test_a_corrupt_mixture_in_a_mod_file_is_refused_on_load(tmp_path):
    cm = CliffMap.from_components([(1, 0.5, 0.5, 1.0, 0.0, [(1.0, 0.0, 1.0, (0.1, 0, 0, 1))])])
    grid = GridSpec(origin=(0.0, 0.0), resolution=1.0, shape=(1, 1))
    path = cliff_to_mod(cm, grid).save(tmp_path / "m.npz")
    with np.load(path) as z:
        arrays = {k: z[k].copy() for k in z.files}
    arrays["mixture_weight"][0, 0] = -1.0
    np.savez(tmp_path / "bad.npz", **arrays)
    with pytest.raises(ModFormatError, match="bad.npz: .*weight P = -1 < 0"):
        MapOfDynamics.load(tmp_path / "bad.npz")


# ---------------------------------------------------------------------- intensity
INTENSITY_XML = """<map><parameters><cell_size>0.5</cell_size><x_min>0</x_min><y_min>0</y_min>
<x_max>1</x_max><y_max>1</y_max></parameters><cells>
<cell><row>0</row><col>0</col><value>1</value></cell>
<cell><row>0</row><col>1</col><value>2</value></cell>
<cell><row>1</row><col>1</col><value>5</value></cell>
</cells></map>"""


def test_intensity_reader_writer_and_area_mean(tmp_path):
    im = read_intensity(write(tmp_path, "i.xml", INTENSITY_XML))
    assert im.grid.shape == (2, 2) and im.grid.resolution == 0.5
    assert im.values.tolist() == [[1.0, 2.0], [0.0, 5.0]]  # row = +y, unlisted cells 0
    back = read_intensity(write_intensity(tmp_path / "j.xml", im))
    np.testing.assert_array_equal(back.values, im.values)
    assert back.grid == im.grid
    # onto one 1 m cell: the area mean (1 + 2 + 0 + 5) / 4 = 2
    one = GridSpec(origin=(0.0, 0.0), resolution=1.0, shape=(1, 1))
    assert intensity_on(im, one)[0, 0] == pytest.approx(2.0)


@pytest.mark.parametrize("edit, match", [
    (lambda t: t.replace("<value>2</value>", "<value>-2</value>"), "value -2 < 0"),
    (lambda t: t.replace("<row>1</row>", "<row>4</row>"), r"\(row 4, col 1\) is outside"),
    (lambda t: t.replace("<cell_size>0.5</cell_size>", "<cell_size>0</cell_size>"), "> 0"),
    (lambda t: t.replace("<cells>", "<cells"), "not well-formed"),
])
def test_bad_intensity_files_give_one_line(tmp_path, edit, match):
    with pytest.raises(ImportFormatError, match=match):
        read_intensity(write(tmp_path, "bad.xml", edit(INTENSITY_XML)))


# ---------------------------------------------------------------------- registration
def test_mod_grid_is_aligned_with_the_map_and_covers_it():
    m = GridSpec(origin=(-0.3, 0.1), resolution=0.1, shape=(25, 33))
    g = mod_grid_for_map(m, 0.5)
    assert g.origin == m.origin and g.shape == (5, 7)  # ⌈2.5/0.5⌉, ⌈3.3/0.5⌉
    with pytest.raises(ImportFormatError, match="neither a multiple nor a divisor"):
        mod_grid_for_map(m, 0.25)


def test_misaligned_intensity_is_refused_with_the_offset_unless_resample():
    grid = GridSpec(origin=(0.0, 0.0), resolution=1.0, shape=(2, 2))
    shifted = IntensityMap(grid=GridSpec(origin=(0.25, 0.0), resolution=0.5, shape=(4, 4)),
                           values=np.ones((4, 4)), source="i.xml")
    assert alignment_offset(shifted.grid, grid) == pytest.approx((0.25, 0.0))
    with pytest.raises(ImportFormatError, match=r"offset by \(\+0.25, \+0\) m"):
        intensity_on(shifted, grid)
    v = intensity_on(shifted, grid, resample=True)  # cell (0, 0): ¾ covered → mean 0.75
    assert v[0, 0] == pytest.approx(0.75) and v[0, 1] == pytest.approx(1.0)


def test_histogram_csv_round_trip_and_registration(tmp_path):
    p = write(tmp_path, "h.csv", "x,y,h0,h1,h2,h3\n0.25,0.25,1,0,0,0\n0.75,0.25,0,2,0,0\n"
                                 "0.25,0.75,0,0,3,0\n0.75,0.75,0,0,0,4\n")
    t = read_histogram_csv(p)
    assert t.bins == 4 and t.histograms.sum() == 10
    back = read_histogram_csv(write_histogram_csv(tmp_path / "k.csv", t))
    np.testing.assert_array_equal(back.histograms, t.histograms)
    mod = histograms_to_mod(t, GridSpec(origin=(0.0, 0.0), resolution=1.0, shape=(1, 1)))
    assert mod.histograms[0, 0].tolist() == [1, 2, 3, 4]  # counts conserved, aligned
    off = HistogramTable(xy=t.xy + 0.1, histograms=t.histograms, source="h.csv")
    with pytest.raises(ImportFormatError, match=r"offset by \(\+0.1, \+0.1\) m"):
        histograms_to_mod(off, GridSpec(origin=(0.0, 0.0), resolution=0.5, shape=(2, 2)))
    with pytest.raises(ImportFormatError, match="bin 1 is -2 < 0"):
        read_histogram_csv(write(tmp_path, "n.csv", "0.25,0.25,1,-2\n"))


# ---------------------------------------------------------------------- the shipped example
@pytest.fixture(scope="module")
def loop_mod(tmp_path_factory) -> Path:
    out = tmp_path_factory.mktemp("loop") / "mod.npz"
    rc = egomod_cli.main(["mod", "import", "--cliff", str(EXAMPLES / "cliff_small.xml"),
                          "--intensity", str(EXAMPLES / "intensity_small.xml"),
                          "--map", str(EXAMPLES / "loop_map.yaml"), "--resolution", "0.5",
                          "--out", str(out)])
    assert rc == 0
    return out


def test_smooth_cliff_map_gives_direction_dependent_routes_with_the_defaults(loop_mod):
    from flowplan import Costmap, CostWeights, compare

    mod = MapOfDynamics.load(loop_mod)
    assert mod.mixture is not None
    rho = mod.entropy[mod.valid] / math.log(8)
    assert rho.min() > 1 / 3  # the entropy ramp sees no direction anywhere
    cm = Costmap.from_map(EXAMPLES / "loop_map.yaml", mod=mod)
    c = compare(cm, (1.0, 4.5), (11.0, 4.5))
    fwd, back = c.forward, c.backward
    assert min(fwd.result.path_xy[:, 1]) > 3.5  # along the upper corridor, with the flow
    assert min(back.result.path_xy[:, 1]) < 2.5  # back along the lower one, with the flow
    assert back.metrics.against_flow_ungated_share < 0.05
    blind = compare(cm.with_weights(CostWeights(confidence="entropy")), (1.0, 4.5), (11.0, 4.5))
    assert blind.forward.result.cost == pytest.approx(blind.backward.result.cost, rel=1e-9)
    # direction-blind, the way back runs against the flow; only the ungated share says so
    assert blind.backward.metrics.against_flow_ungated_share > 0.75  # 8 m of 10 m
    assert blind.backward.metrics.against_flow_share == 0.0


def test_import_cli_refuses_a_location_outside_the_map(tmp_path, capsys):
    bad = write(tmp_path, "c.xml", CLIFF_XML.replace("<x>1.5</x>", "<x>1.4</x>")
                .replace("<x_max>1.5</x_max>", "<x_max>40</x_max>")
                .replace("<x>0.5</x>", "<x>30</x>"))
    rc = egomod_cli.main(["mod", "import", "--cliff", str(bad), "--map",
                          str(EXAMPLES / "loop_map.yaml"), "--resolution", "0.5",
                          "--out", str(tmp_path / "m.npz")])
    err = capsys.readouterr().err
    assert rc == 2 and err.count("\n") == 1 and "location id 7 at (30, 0.5) m is outside" in err
    assert not (tmp_path / "m.npz").exists()
