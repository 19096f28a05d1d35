"""Realistic walking in the scene schema: passages, lateral drift, Poisson arrivals, parties,
ring waiting sets, standing people, entries along the journey, the social force model.

Tiny shapely rooms and a few simulated seconds; each test checks what the key is for.
"""

from __future__ import annotations

import math

import numpy as np
import pytest
import shapely

from egomod.errors import ConfigError
from egomod.sim.crowd import _point_along, _reflect, simulate
from egomod.sim.scene import PassageStep, WaypointStep, parse_scene

HALL = shapely.box(0, 0, 12, 4)  # a 12 m x 4 m hall


def to_and_fro(steps, **group) -> dict:
    g = {"name": "w", "count": 8, "speed": {"mean": 1.2, "std": 0.1}, "interval_s": 1.0,
         "spawn": [1.0, 2.0], "journey": {"kind": "back_and_forth", "steps": steps}}
    g.update(group)
    return {"warmup_s": 0.0, "groups": [g]}


def crossing_y(tr, x: float) -> np.ndarray:
    """The y [m] at which each agent first crosses the vertical line ``x``."""
    ys = []
    for i in tr.ids:
        tk = tr.track(i)
        k = np.flatnonzero((tk[:-1, 2] - x) * (tk[1:, 2] - x) <= 0)
        if len(k):
            ys.append(tk[k[0], 3])
    return np.array(ys)


# ---------------------------------------------------------------------- passages
def test_a_passage_point_follows_its_offset_exactly():
    p = PassageStep(a=(0.0, 0.0), b=(4.0, 0.0), margin_m=0.5)
    assert p.midpoint == (2.0, 0.0) and p.half_width == pytest.approx(1.5)
    assert p.point(0.5) == pytest.approx((2.75, 0.0))
    assert p.point(-1.0) == pytest.approx((0.5, 0.0))  # margin_m from the end
    q = PassageStep(a=(1.0, 1.0), b=(1.0, 5.0), margin_m=0.0)
    assert q.point(1.0) == pytest.approx((1.0, 5.0))


@pytest.mark.parametrize(("u", "expected"), [(0.3, 0.3), (1.2, 0.8), (-1.5, -0.5), (3.5, -0.5),
                                             (1.0, 1.0), (-1.0, -1.0)])
def test_offsets_reflect_into_the_unit_interval(u, expected):
    assert _reflect(u) == pytest.approx(expected)


def test_passages_spread_a_stream_across_the_hall_where_waypoints_make_a_line():
    # Agents walk one way down the hall and leave at its end (a new one enters). Through
    # passages spanning its width they cross the middle at their own offsets; through centre
    # waypoints, on one line.
    def crossings(steps) -> np.ndarray:
        data = to_and_fro(steps, count=4, interval_s=1.5, lateral_spread=1.0,
                          lateral_drift=0.0)
        data["groups"][0]["journey"]["kind"] = "path"
        return crossing_y(simulate(parse_scene(data, geometry=HALL), HALL, duration_s=25,
                                   seed=0), 6.0)

    wide = crossings([{"passage": [[1.5, 0.0], [1.5, 4.0]]},
                      {"passage": [[11.0, 0.0], [11.0, 4.0]]}])
    line = crossings([[1.5, 2.0], [11.0, 2.0]])
    assert len(wide) >= 10 and len(line) >= 10
    assert np.ptp(wide) > 1.5 and np.ptp(line) < 0.3
    assert (wide > 0.2).all() and (wide < 3.8).all()  # margin_m keeps them off the walls


def test_zero_drift_keeps_an_agent_on_its_lane_and_drift_moves_it():
    steps = [{"passage": [[1.0, 0.0], [1.0, 4.0]]}, {"passage": [[6.0, 0.0], [6.0, 4.0]]},
             {"passage": [[11.0, 0.0], [11.0, 4.0]]}]

    def lane_spread(drift: float) -> float:
        """How far the lone agent's y varies once it walks its journey (after the first
        passage it was spawned beside)."""
        data = to_and_fro(steps, count=1, lateral_drift=drift, speed=1.2)
        tr = simulate(parse_scene(data, geometry=HALL), HALL, duration_s=40, seed=2)
        tk = tr.track(0)
        return float(np.ptp(tk[tk[:, 0] > 10.0, 3]))

    assert lane_spread(0.0) < 0.05
    assert lane_spread(0.6) > 0.3


def test_passage_validation_names_the_field():
    short = to_and_fro([{"passage": [[1.0, 1.9], [1.0, 2.3]]}, [10.0, 2.0]])
    with pytest.raises(ConfigError, match=r"steps\[0\]\.passage.*not longer than twice"):
        parse_scene(short)
    walled = shapely.box(0, 0, 12, 4).difference(shapely.box(5.9, 1.0, 6.1, 1.5))
    through = to_and_fro([{"passage": [[6.0, 0.0], [6.0, 4.0]]}, [10.0, 2.0]])
    with pytest.raises(ConfigError, match=r"steps\[0\]\.passage: the passage's usable part"):
        parse_scene(through, geometry=walled)
    with pytest.raises(ConfigError, match="a passage is two points"):
        parse_scene(to_and_fro([{"passage": [[1.0, 0.0]]}, [10.0, 2.0]]))


# ---------------------------------------------------------------------- arrivals and parties
def poisson(rate: float, count: int, **group) -> dict:
    g = {"name": "visitors", "count": count, "speed": 1.3, "arrival_rate_per_min": rate,
         "spawn": [1.0, 2.0], "spawn_jitter_m": 0.6,
         "journey": {"kind": "path", "steps": [[1.5, 2.0], [10.5, 2.0]]}}
    g.update(group)
    return {"warmup_s": 0.0, "groups": [g]}


def test_poisson_arrivals_come_at_the_asked_rate_and_respect_the_cap():
    tr = simulate(parse_scene(poisson(20.0, 50), geometry=HALL), HALL, duration_s=180, seed=0)
    n = tr.stats["n_agents_entered"]
    assert abs(n - 60) < 3 * math.sqrt(60)  # 20/min for 3 min; Poisson spread
    first = np.array([tr.track(i)[0, 0] for i in tr.ids])
    gaps = np.diff(np.sort(first))
    assert gaps.std() / gaps.mean() > 0.6  # exponential gaps (cv 1), not a fixed interval
    capped = simulate(parse_scene(poisson(40.0, 2), geometry=HALL), HALL, duration_s=60,
                      seed=0)
    assert max(len(rows) for _, rows in capped.frames()) <= 2
    assert capped.stats["n_balked"] > 0 and capped.stats["n_respawned"] == 0


def test_arrivals_are_seeded_and_only_for_paths():
    a = simulate(parse_scene(poisson(10.0, 9), geometry=HALL), HALL, duration_s=20, seed=5)
    b = simulate(parse_scene(poisson(10.0, 9), geometry=HALL), HALL, duration_s=20, seed=5)
    assert np.array_equal(a.data, b.data)
    loop = poisson(10.0, 5, journey={"kind": "loop", "steps": [[1.5, 2.0], [10.5, 2.0]]})
    with pytest.raises(ConfigError, match="arrival_rate_per_min: Poisson arrivals need a 'path'"):
        parse_scene(loop)


def test_parties_enter_together_and_walk_together():
    data = poisson(6.0, 30, party_size=[3, 3], speed={"mean": 1.2, "std": 0.3})
    tr = simulate(parse_scene(data, geometry=HALL), HALL, duration_s=40, seed=1)
    first = {int(i): tr.track(i)[0, 0] for i in tr.ids}
    by_time: dict[float, list[int]] = {}
    for i, t in first.items():
        by_time.setdefault(round(t, 3), []).append(i)
    parties = list(by_time.values())
    assert len(parties) >= 2 and all(len(p) == 3 for p in parties)
    for p in parties:  # one desired speed: they stay within a couple of metres all the way
        t0 = first[p[0]]
        for t in np.arange(t0, t0 + 5.0, 0.5):
            rows = tr.frame(round(t, 1))
            xy = rows[np.isin(rows[:, 1], p), 2:4]
            if len(xy) == 3:
                assert np.ptp(xy[:, 0]) < 2.5
    with pytest.raises(ConfigError, match="party_size: parties of up to 4 do not fit"):
        parse_scene(poisson(6.0, 3, party_size=[2, 4]))


# ---------------------------------------------------------------------- stopping, standing
def test_a_ring_waiting_set_has_its_positions_on_the_ring():
    data = to_and_fro([[1.0, 2.0], {"wait": "chat"}])
    data["waiting_sets"] = {"chat": {"around": [6.0, 2.0], "count": 4, "radius_m": 1.0,
                                     "wait_s": 3.0}}
    data["groups"][0]["journey"]["kind"] = "loop"
    scene = parse_scene(data, geometry=HALL)
    assert np.allclose(scene.waiting_set("chat").positions,
                       [(7.0, 2.0), (6.0, 3.0), (5.0, 2.0), (6.0, 1.0)])
    data["waiting_sets"]["chat"]["radius_m"] = 0.2
    with pytest.raises(ConfigError, match="radius_m: 4 people on a ring of radius 0.2 m"):
        parse_scene(data)
    data["waiting_sets"]["chat"]["positions"] = [[1.0, 1.0]]
    with pytest.raises(ConfigError, match="exactly one of 'positions'"):
        parse_scene(data)


def test_standing_people_stand_still_and_walkers_go_round_them():
    data = to_and_fro([[1.0, 2.0], [11.0, 2.0]], count=3)
    data["standing"] = [[6.0, 2.0], [6.0, 2.6]]
    scene = parse_scene(data, geometry=HALL)
    assert scene.n_agents == 5
    tr = simulate(scene, HALL, duration_s=20, seed=0)
    for i in (0, 1):  # standing people get the first ids and keep their spot (stepping
        tk = tr.track(i)  # aside a little when someone squeezes past, as people do)
        assert len(tk) == len(tr.times)
        moved = np.hypot(*(tk[:, 2:4] - np.array(data["standing"][i])).T)
        assert np.median(moved) < 0.05 and moved.max() < 0.6
    # nobody walks through them: at every frame the walkers keep clear of the standing bodies
    closest = min(
        float(np.min(np.hypot(*(rows[rows[:, 1] >= 2, None, 2:4]
                                - rows[None, rows[:, 1] < 2, 2:4]).transpose(2, 0, 1))))
        for _, rows in tr.frames())
    assert closest > 0.3
    assert tr.stats["n_standing"] == 2


def test_entering_along_the_journey_populates_a_loop_at_once():
    steps = [{"passage": [[1.0, 0.0], [1.0, 4.0]]}, {"passage": [[11.0, 0.0], [11.0, 4.0]]}]
    data = to_and_fro(steps, count=6, interval_s=0.0, spawn_along_journey=True)
    tr = simulate(parse_scene(data, geometry=HALL), HALL, duration_s=0.1, seed=3)
    x = tr.data[:, 2]
    assert len(x) == 6 and np.ptp(x) > 4.0  # spread along the hall, not bunched at a spawn
    # the point at a fraction of the closed centre line, and the step walked to next
    p, nxt = _point_along([WaypointStep((0.0, 0.0)), WaypointStep((4.0, 0.0))], 0.25)
    assert p == pytest.approx((2.0, 0.0)) and nxt == 1
    p, nxt = _point_along([WaypointStep((0.0, 0.0)), WaypointStep((4.0, 0.0))], 0.75)
    assert p == pytest.approx((2.0, 0.0)) and nxt == 0
    bad = to_and_fro([[1.0, 2.0], [11.0, 2.0]], spawn_along_journey=True)
    with pytest.raises(ConfigError, match="spawn_along_journey: only for loop"):
        parse_scene(bad)


# ---------------------------------------------------------------------- models
def test_the_social_force_model_runs_deterministically_and_checks_its_keys():
    steps = [{"passage": [[1.0, 0.0], [1.0, 4.0]]}, {"passage": [[11.0, 0.0], [11.0, 4.0]]}]
    data = {**to_and_fro(steps), "model": {"kind": "social_force", "reaction_time_s": 0.4}}
    scene = parse_scene(data, geometry=HALL)
    assert scene.model.kind == "social_force" and scene.model.reaction_time_s == 0.4
    assert scene.to_dict()["model"]["kind"] == "social_force"
    a = simulate(scene, HALL, duration_s=8, seed=0)
    b = simulate(scene, HALL, duration_s=8, seed=0)
    assert np.array_equal(a.data, b.data)
    assert np.median(np.hypot(a.data[:, 4], a.data[:, 5])) > 0.8  # they walk
    assert shapely.contains_xy(HALL, a.data[:, 2], a.data[:, 3]).all()
    wrong = {**data, "model": {"kind": "social_force", "range_neighbor_repulsion": 0.2}}
    with pytest.raises(ConfigError, match="model.range_neighbor_repulsion: unknown key"):
        parse_scene(wrong)
