"""rerun recording read back (entities, static data, path points) and the matplotlib PNGs."""

from __future__ import annotations

import numpy as np
import pytest
from test_flowplan_support import OFFICE

from egomod.mod import MapOfDynamics
from flowplan import Costmap, compare, viz


@pytest.fixture(scope="module")
def office_comparison():
    cm = Costmap.from_map(OFFICE, mod=MapOfDynamics.load(OFFICE / "mod.npz"))
    return cm, compare(cm, "A", "B")


def read_rrd(path):
    from rerun.chunk import RrdReader

    chunks = {}
    for c in RrdReader(path).stream().to_chunks():
        chunks.setdefault(c.entity_path, []).append(c)
    return chunks


def column(chunks, entity, name):
    for c in chunks[entity]:
        rb = c.to_record_batch()
        if name in rb.schema.names:
            return rb.column(name).to_pylist()
    raise AssertionError(f"{entity} has no {name}")


def test_rrd_has_the_entity_tree_and_the_paths(tmp_path, office_comparison):
    cm, comp = office_comparison
    out = viz.save_rrd(tmp_path / "office.rrd", cm, comp.routes, title="office")
    chunks = read_rrd(out)
    for entity in ("/world", "/world/map/occupancy", "/world/mod/flow", "/world/mod/entropy",
                   "/world/mod/direction", "/world/cost/flow_layer", "/world/places",
                   "/world/plan/A_to_B/path", "/world/plan/B_to_A/path",
                   "/world/plan/A_to_B/metrics", "/world/plan/B_to_A/metrics",
                   "/world/plan/summary"):
        assert entity in chunks, entity
        assert all(c.timeline_names == [] for c in chunks[entity]), "logged static"
    for route in comp.routes:
        strips = column(chunks, f"/world/plan/{route.label}/path", "LineStrips2D:strips")
        np.testing.assert_allclose(np.array(strips[0][0]), route.result.path_xy, atol=1e-5)
        text = column(chunks, f"/world/plan/{route.label}/metrics", "TextDocument:text")[0][0]
        assert f"{route.metrics.cost:.2f}" in text
    labels = column(chunks, "/world/places", "Points2D:labels")[0]
    assert {"A", "B", "door_west"} <= set(labels)
    # the images are the grid (GridSpec row order), one pixel per cell
    buf = column(chunks, "/world/map/occupancy", "Image:format")[0][0]
    assert (buf["height"], buf["width"]) == cm.shape


def test_pngs(tmp_path, office_comparison):
    cm, comp = office_comparison
    for path in (viz.plot_routes(tmp_path / "r.png", cm, comp.routes),
                 viz.plot_costmap(tmp_path / "c.png", cm)):
        assert path.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n" and path.stat().st_size > 20_000
    assert not list(tmp_path.glob(".*.tmp"))  # written atomically, no leftovers
