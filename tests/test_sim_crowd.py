"""Crowd simulation on JuPedSim (egomod.sim.crowd) and scenes as data (egomod.sim.scene).

Small and fast: tiny shapely rooms and a few simulated seconds, except one short office run
(the doors' circulation). Scene files are only loaded and validated here, not run for long.
"""

from __future__ import annotations

import copy
import math
from pathlib import Path

import numpy as np
import pytest
import shapely
import yaml

from egomod.errors import ConfigError, InvalidArgumentError
from egomod.sim.crowd import COLUMNS, Trajectories, simulate, simulation_area
from egomod.sim.scene import (
    QueueStep,
    WaitStep,
    WaypointStep,
    list_scenes,
    load_scene,
    parse_scene,
)

# Two 5 m × 4 m rooms joined by a 1.2 m door in a 0.2 m wall at x = 5.
ROOMS = shapely.box(0, 0, 10, 4).difference(shapely.box(4.9, 0, 5.1, 1.4)).difference(
    shapely.box(4.9, 2.6, 5.1, 4)
)


def loop_scene(**group) -> dict:
    g = {
        "name": "walkers",
        "count": 3,
        "speed": {"mean": 1.2, "std": 0.2},
        "interval_s": 0.5,
        "journey": {"kind": "loop", "steps": [[2, 2], [8, 2], [8, 3.2], [2, 3.2]]},
    }
    g.update(group)
    return {"warmup_s": 1.0, "groups": [g]}


def write(tmp_path: Path, data: dict, name: str = "bad.yaml") -> Path:
    p = tmp_path / name
    p.write_text(yaml.safe_dump(data))
    return p


# ---------------------------------------------------------------------- determinism, rate
def test_same_seed_gives_identical_trajectories_and_another_seed_differs():
    scene = parse_scene(loop_scene(), geometry=ROOMS)
    a = simulate(scene, ROOMS, duration_s=4.0, seed=3)
    b = simulate(scene, ROOMS, duration_s=4.0, seed=3)
    c = simulate(scene, ROOMS, duration_s=4.0, seed=4)
    assert a.data.dtype == np.float64 and a.data.shape[1] == 6
    assert np.array_equal(a.data, b.data)  # bit-identical, JuPedSim ids notwithstanding
    assert a.data.shape == c.data.shape and not np.array_equal(a.data, c.data)
    assert a.metadata["seed"] == 3 and a.metadata["stats"] == b.metadata["stats"]


@pytest.mark.parametrize("record_dt", [0.1, 0.25])
def test_frames_are_at_the_fixed_record_rate_after_the_warmup(record_dt):
    scene = parse_scene(loop_scene(), geometry=ROOMS)
    tr = simulate(scene, ROOMS, duration_s=3.0, seed=0, record_dt=record_dt, warmup_s=2.0)
    t = tr.times
    assert len(t) == round(3.0 / record_dt)
    assert t[0] == pytest.approx(2.0)
    assert np.allclose(np.diff(t), record_dt)
    assert tr.record_dt == record_dt and tr.metadata["record_rate_hz"] == pytest.approx(
        1 / record_dt)
    # Every agent appears once per frame, rows sorted by (t, id).
    for _, rows in tr.frames():
        assert list(rows[:, 1]) == [0, 1, 2]
    assert tr.metadata["columns"] == list(COLUMNS)


def test_velocity_is_the_backward_difference_over_one_period():
    scene = parse_scene(loop_scene(count=1, speed=1.0), geometry=ROOMS)
    tr = simulate(scene, ROOMS, duration_s=2.0, seed=0)
    tk = tr.track(0)
    v = (tk[1:, 2:4] - tk[:-1, 2:4]) / tr.record_dt
    assert np.allclose(tk[1:, 4:6], v)
    # Walking straight on, alone, the agent walks at its desired speed.
    assert np.median(np.hypot(tk[:, 4], tk[:, 5])) == pytest.approx(1.0, abs=0.01)


def test_agents_stay_in_the_walkable_area_and_keep_moving():
    scene = parse_scene(loop_scene(count=4, speed=1.3), geometry=ROOMS)
    tr = simulate(scene, ROOMS, duration_s=6.0, seed=1)
    inside = shapely.contains_xy(ROOMS, tr.data[:, 2], tr.data[:, 3])
    assert inside.all()
    # Each agent is at least its radius (0.2 m) from every wall.
    d = shapely.distance(ROOMS.boundary, shapely.points(tr.data[:, 2:4]))
    assert d.min() > 0.19
    assert tr.stats["stalled_share"] < 0.05


def test_path_journeys_replace_agents_that_leave():
    data = loop_scene(count=2, speed=1.3, journey={"kind": "path", "steps": [[1, 2], [3.5, 2]]})
    tr = simulate(parse_scene(data, geometry=ROOMS), ROOMS, duration_s=6.0, seed=0)
    assert tr.stats["n_respawned"] >= 2  # 2.5 m at 1.3 m/s: each leaves within ~2 s
    assert len(tr.ids) == tr.stats["n_agents_entered"] > 2
    counts = [len(rows) for _, rows in tr.frames()]
    assert max(counts) == 2


# ---------------------------------------------------------------------- queues and waits
def test_a_queue_holds_its_head_for_the_service_time_and_the_rest_until_served():
    data = {
        "warmup_s": 0.0,
        "queues": {"desk": {"positions": [[6.0, 2.0], [5.4, 2.0], [4.8, 2.0]],
                            "service_time_s": 3.0}},
        "groups": [{
            "name": "p", "count": 2, "speed": 1.0, "interval_s": 0.5, "spawn": [1.0, 2.0],
            "spawn_jitter_m": 0.0,
            "journey": {"kind": "path", "steps": [[1.0, 2.0], {"queue": "desk"}, [9.0, 3.0]]},
        }],
    }
    room = shapely.box(0, 0, 10, 4)
    tr = simulate(parse_scene(data, geometry=room), room, duration_s=14.0, seed=0)
    spans = []
    for agent in (0, 1):
        tk = tr.track(agent)
        at_head = tk[np.hypot(tk[:, 2] - 6.0, tk[:, 3] - 2.0) < 0.3, 0]
        spans.append((at_head.min(), at_head.max()))
    (a0, a1), (b0, b1) = spans
    # The head stays for the service time (3 s; the clock starts within ARRIVE_M = 0.5 m of the
    # head position, this window is 0.3 m, and the controller ticks every 0.1 s),
    assert 2.6 <= a1 - a0 <= 3.6
    # the second agent cannot reach the head before the first one is served and leaves,
    assert b0 > a1
    # and is served for 3 s in its turn.
    assert 2.6 <= b1 - b0 <= 3.6


def test_a_waiting_set_keeps_each_agent_for_its_wait():
    data = {
        "warmup_s": 0.0,
        "waiting_sets": {"chairs": {"positions": [[8.0, 1.0], [8.0, 3.0]], "wait_s": 2.0}},
        "groups": [{
            "name": "p", "count": 2, "speed": 1.2, "interval_s": 0.0, "spawn": [2.0, 2.0],
            "journey": {"kind": "loop", "steps": [[2.0, 2.0], {"wait": "chairs", "wait_s": 4.0}]},
        }],
    }
    room = shapely.box(0, 0, 10, 4)
    scene = parse_scene(data, geometry=room)
    assert scene.groups[0].journey.steps[1] == WaitStep("chairs", 4.0, field=(
        "groups[0].journey.steps[1].wait"))
    tr = simulate(scene, room, duration_s=12.0, seed=0)
    seats = np.array([[8.0, 1.0], [8.0, 3.0]])
    for agent in (0, 1):
        tk = tr.track(agent)
        d = np.min(np.hypot(tk[:, 2, None] - seats[:, 0], tk[:, 3, None] - seats[:, 1]), axis=1)
        t_seat = tk[d < 0.3, 0]
        assert len(t_seat), f"agent {agent} never sat down"
        first = t_seat[t_seat < t_seat.min() + 6.0]  # the first visit
        assert 3.8 <= first.max() - first.min() <= 4.6  # the step's wait_s overrides the set's


# ---------------------------------------------------------------------- the office scene
def test_office_base_doors_carry_opposite_circulation():
    from egomod.maps import SiteGeometry, load_places
    from egomod.paths import resolve_site

    site = resolve_site("office")
    scene = load_scene(site / "scenes" / "office_base.yaml")
    assert scene.n_agents == 6
    tr = simulate(scene, SiteGeometry.load(site), duration_s=60.0, seed=0, warmup_s=30.0)
    places = load_places(site / "places.yaml")
    d = tr.data
    vy = {}
    for door in ("door_west", "door_east"):
        p = places[door]
        near = (np.abs(d[:, 2] - p.x) < 0.6) & (np.abs(d[:, 3] - p.y) < 0.3)
        assert near.sum() > 20, f"nobody went through {door}"
        vy[door] = d[near, 5]
    # Room (north) -> corridor (south) through the west door, corridor -> room through the east.
    assert np.mean(vy["door_west"] < 0) > 0.95 and np.mean(vy["door_east"] > 0) > 0.95
    # A -> B is shorter through door_west: the route that goes WITH the flow is the short one.
    a, b, w, e = (places[k] for k in ("A", "B", "door_west", "door_east"))
    via = {door.name: math.dist(a.xy, door.xy) + math.dist(door.xy, b.xy) for door in (w, e)}
    assert via["door_west"] < via["door_east"]


def test_the_shipped_office_mod_carries_its_provenance():
    from egomod.mod import MapOfDynamics
    from egomod.paths import resolve_site

    mod = MapOfDynamics.load(resolve_site("office") / "mod_ground_truth.npz")
    m = mod.metadata
    assert m["scene_file"] == "maps/office/scenes/office_base.yaml"
    assert (m["seed"], m["duration_s"], m["record_rate_hz"]) == (0, 300.0, 10.0)
    assert mod.grid.resolution == pytest.approx(0.3)


# ---------------------------------------------------------------------- scene files
def test_every_shipped_scene_loads_and_validates():
    hospital = list_scenes("hospital")
    office = list_scenes("office")
    assert len(hospital) == 14
    assert {p.stem for p in office} >= {"office_base"} and 5 <= len(office) <= 7
    patterns = set()
    for p in hospital:
        s = load_scene(p)  # places and walkable area come from the site folder
        assert 10 <= s.n_agents <= 15, p.name
        assert s.description and s.sha256 and s.source == str(p)
        patterns.add(repr([(g.journey.kind, g.journey.steps) for g in s.groups]))
    assert len(patterns) == 14  # every scene has its own movement pattern
    for p in office:
        s = load_scene(p)
        assert {g.name for g in s.groups} == {"l_path", "corridor_loop", "door_loop"}
    base = load_scene(office[[q.stem for q in office].index("office_base")])
    steps = {g.name: g.journey.steps for g in base.groups}
    assert all(isinstance(s, WaypointStep) for s in steps["door_loop"])


def test_scene_steps_resolve_place_names_and_shorthand():
    places = {"desk": (6.0, 2.0), "door": (5.0, 2.0)}
    data = {
        "queues": {"q": {"positions": ["desk", [6.6, 2.0]], "service_time_s": 5}},
        "groups": [{"name": "g", "count": 1, "speed": 1.0, "journey": {
            "kind": "loop",
            "steps": ["door", [2, 2], {"waypoint": "desk", "distance_m": 0.2}, {"queue": "q"}],
        }}],
    }
    s = parse_scene(data, places=places, geometry=ROOMS)
    steps = s.groups[0].journey.steps
    assert steps[0] == WaypointStep((5.0, 2.0), field="groups[0].journey.steps[0]")
    assert steps[2].distance_m == 0.2 and steps[2].point == (6.0, 2.0)
    assert isinstance(steps[3], QueueStep) and s.queue("q").positions[0] == (6.0, 2.0)
    assert s.groups[0].spawn == (5.0, 2.0)  # default: the journey's first point
    assert s.to_dict()["groups"][0]["journey"]["steps"][0] == {
        "waypoint": [5.0, 2.0], "distance_m": 0.5}


# ---------------------------------------------------------------------- schema errors
def _error(tmp_path, data, **kw) -> str:
    p = write(tmp_path, data)
    with pytest.raises(ConfigError) as e:
        load_scene(p, **kw)
    msg = str(e.value)
    assert str(p) in msg  # every message names the file
    return msg


def test_unknown_key_names_the_file_and_the_field_path(tmp_path):
    data = loop_scene()
    data["groups"].append(copy.deepcopy(data["groups"][0]) | {"name": "more"})
    data["groups"][1]["journey"]["knd"] = "loop"
    assert "groups[1].journey.knd: unknown key 'knd'" in _error(tmp_path, data)
    data["groups"][1]["journey"].pop("knd")
    data["groups"][1]["journey"]["kind"] = "lop"
    assert "groups[1].journey.kind: unknown journey kind 'lop'" in _error(tmp_path, data)
    top = dict(loop_scene(), warmup=3)
    assert "warmup: unknown key" in _error(tmp_path, top)


def test_a_waypoint_outside_the_walkable_area_is_named_with_its_point(tmp_path):
    data = loop_scene()
    data["groups"][0]["journey"]["steps"][1] = [5.0, 0.5]  # inside the wall at x = 5
    msg = _error(tmp_path, data, geometry=ROOMS)
    assert "groups[0].journey.steps[1]" in msg and "(5.000, 0.500)" in msg
    # A scene loaded without geometry is checked again when simulated.
    scene = load_scene(write(tmp_path, data, "ok_without_geometry.yaml"))
    with pytest.raises(ConfigError, match=r"steps\[1\].*\(5\.000, 0\.500\)"):
        simulate(scene, ROOMS, duration_s=1.0, seed=0)


def test_zero_agents_is_an_error(tmp_path):
    assert "groups[0].count: must be >= 1" in _error(tmp_path, loop_scene(count=0))
    assert "groups: a scene needs a non-empty list" in _error(tmp_path, {"groups": []})


@pytest.mark.parametrize(
    "patch, expected",
    [
        ({"speed": {"mean": -1}}, "groups[0].speed.mean: must be > 0.0"),
        ({"journey": {"kind": "loop", "steps": [[2, 2]]}}, "groups[0].journey.steps: must be"),
        ({"journey": {"kind": "loop", "steps": ["nowhere", [2, 2]]}},
         "groups[0].journey.steps[0]: place 'nowhere' given by name, but no places"),
        ({"journey": {"kind": "loop", "steps": [[2, 2], {"queue": "nope"}]}},
         "groups[0].journey.steps[1].queue: no queue 'nope'"),
        ({"journey": {"kind": "path", "steps": [[2, 2], {"wait": "w"}]}},
         "groups[0].journey.steps[1]: a 'path' journey must end at a waypoint"),
        ({"journey": {"kind": "back_and_forth", "steps": [[2, 2], {"wait": "w"}, [8, 2]]}},
         "groups[0].journey.steps[1].wait: 'w' appears twice in one journey"),
    ],
)
def test_bad_values_name_their_field(tmp_path, patch, expected):
    data = loop_scene(**patch)
    data["waiting_sets"] = {"w": {"positions": [[8, 2]], "wait_s": 1}}
    assert expected in _error(tmp_path, data)


def test_unreadable_yaml_is_a_config_error(tmp_path):
    p = tmp_path / "broken.yaml"
    p.write_text("groups: [\n")
    with pytest.raises(ConfigError, match="broken.yaml: not valid YAML"):
        load_scene(p)


def test_bad_simulate_arguments():
    scene = parse_scene(loop_scene(), geometry=ROOMS)
    with pytest.raises(InvalidArgumentError, match="record_dt = 0.015 s must be"):
        simulate(scene, ROOMS, duration_s=1.0, seed=0, record_dt=0.015)
    with pytest.raises(InvalidArgumentError, match="seed"):
        simulate(scene, ROOMS, duration_s=1.0, seed=-1)
    with pytest.raises(InvalidArgumentError, match="duration_s"):
        simulate(scene, ROOMS, duration_s=0.0, seed=0)


def test_narrow_slits_are_closed_before_simulating():
    # Two obstacles 0.1 m apart: JuPedSim would route agents through the slit.
    room = shapely.box(0, 0, 6, 4).difference(shapely.box(2, 1, 2.95, 3)).difference(
        shapely.box(3.05, 1, 4, 3))
    area = simulation_area(room)
    assert area.area < room.area
    assert not area.contains(shapely.Point(3.0, 2.0))  # the slit is gone
    assert area.contains(shapely.Point(1.0, 2.0))
    assert simulation_area(room, min_passage_m=0).equals(room)


def test_progress_bar_only_when_asked(capsys):
    scene = parse_scene(loop_scene(count=1), geometry=ROOMS)
    simulate(scene, ROOMS, duration_s=0.5, seed=0)
    assert capsys.readouterr().err == ""
    simulate(scene, ROOMS, duration_s=0.5, seed=0, progress=True)
    assert "sim s" in capsys.readouterr().err


def test_trajectories_are_read_only_and_checked():
    with pytest.raises(InvalidArgumentError, match=r"\(N, 6\)"):
        Trajectories(data=np.zeros((3, 4)), record_dt=0.1)
    tr = Trajectories(data=np.zeros((2, 6)), record_dt=0.1)
    with pytest.raises(ValueError):
        tr.data[0, 0] = 1.0
