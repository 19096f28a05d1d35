"""Closed loop (flowplan.closedloop): episodes, metrics on hand-made trajectories, the CLI."""

from __future__ import annotations

import json
import math

import numpy as np
import pytest

from flowplan import cli
from flowplan.closedloop import (
    ROBOT_RADIUS,
    ClosedLoopSim,
    Errand,
    run_episode,
)
from flowplan.closedloop_metrics import episode_metrics
from flowplan.errors import InvalidArgumentError

DT = 0.1


def _robot(xy) -> np.ndarray:
    """Robot rows (t, x, y, vx, vy, yaw) at 10 Hz through the points ``xy``."""
    xy = np.asarray(xy, dtype=float)
    t = np.arange(len(xy)) * DT
    v = np.vstack([[0, 0], np.diff(xy, axis=0) / DT])
    return np.column_stack([t, xy, v, np.zeros(len(xy))])


def _rows(t, i, x, y, vx=0.0, vy=0.0):
    return [t, i, x, y, vx, vy]


# ---------------------------------------------------------------------- metrics by hand
def test_encounters_counted_per_person_and_in_time():
    robot = _robot([[0, 0]] * 4)
    # gap = distance - 0.35 - 0.2: person 1 at 0.85 m (gap 0.3) in frames 0, 1, then 2.0 m;
    # person 2 at 1.35 m (gap 0.8) in all four frames.
    crowd = []
    for k in range(4):
        crowd.append(_rows(k * DT, 1, 0.85 if k < 2 else 2.0, 0))
        crowd.append(_rows(k * DT, 2, 0, 1.35))
    m = episode_metrics(robot, np.array(crowd), None, radii={1: 0.2, 2: 0.2},
                        robot_radius=ROBOT_RADIUS, dt=DT)
    assert m["encounters_0_5m"] == 1
    assert m["encounters_1_0m"] == 2
    assert m["encounter_time_0_5m_s"] == pytest.approx(0.2)
    assert m["encounter_time_1_0m_s"] == pytest.approx(0.2 + 0.4)
    assert m["min_gap_m"] == pytest.approx(0.3)
    assert m["path_length_m"] == 0.0


def test_against_flow_distance_and_time():
    # The robot moves +x at 1 m/s for 4 periods; a walker 1 m away moves -x at 1 m/s in the
    # first two (against: 180 deg), +x in the last two (with the flow).
    robot = _robot([[0.1 * k, 0] for k in range(5)])
    crowd = [_rows(k * DT, 7, 0.1 * k, 1.0, -1.0 if k <= 2 else 1.0, 0) for k in range(5)]
    m = episode_metrics(robot, np.array(crowd), None, radii={}, robot_radius=ROBOT_RADIUS,
                        dt=DT)
    assert m["against_flow_m"] == pytest.approx(0.2)  # frames 1 and 2
    assert m["against_flow_s"] == pytest.approx(0.2)
    assert m["path_length_m"] == pytest.approx(0.4)
    # A slow "flow" (0.1 m/s) is no flow.
    crowd = [_rows(k * DT, 7, 0.1 * k, 1.0, -0.1, 0) for k in range(5)]
    m = episode_metrics(robot, np.array(crowd), None, radii={}, robot_radius=ROBOT_RADIUS,
                        dt=DT)
    assert m["against_flow_m"] == 0.0


def test_disturbance_against_the_run_without_robot():
    robot = _robot([[0, 0]] * 2)
    # Person 3 near the robot: with it at (1, 0) speed 0.6; without it at (1, 0.5) speed 1.0.
    # Person 4 is far (5 m): not in the vicinity, not counted.
    crowd = np.array([_rows(0, 3, 1, 0, 0.6, 0), _rows(0, 4, 5, 0, 0, 0),
                      _rows(0.1, 3, 1, 0, 0, 0.6), _rows(0.1, 4, 5, 0, 0, 0)])
    ref = np.array([_rows(0, 3, 1, 0.5, 1.0, 0), _rows(0, 4, 5, 3, 1, 0),
                    _rows(0.1, 3, 1, 0.5, 0, 1.0), _rows(0.1, 4, 5, 3, 1, 0)])
    m = episode_metrics(robot, crowd, ref, radii={}, robot_radius=ROBOT_RADIUS, dt=DT)
    assert m["disturbance_speed_loss_mps"] == pytest.approx(0.4)
    assert m["disturbance_deviation_m"] == pytest.approx(0.5)
    assert m["disturbance_samples"] == 2
    assert m["people_near"] == 1
    none = episode_metrics(robot, crowd, None, radii={}, robot_radius=ROBOT_RADIUS, dt=DT)
    assert math.isnan(none["disturbance_speed_loss_mps"])


# ---------------------------------------------------------------------- episodes
def test_no_robot_loop_is_the_crowd_simulation():
    from egomod.maps import Site
    from egomod.sim.crowd import simulate
    from flowplan.closedloop import resolve_scene

    site = Site.load("office")
    scene = resolve_scene(site, "office_sparse")
    sim = ClosedLoopSim(scene, site.geometry, seed=3, duration_s=2.0)
    sim.warm_up()
    while sim.advance():
        pass
    ref = simulate(scene, site.geometry, duration_s=2.0, seed=3)
    np.testing.assert_array_equal(sim.crowd(), ref.data)


def test_an_overlap_is_counted_not_passed_silently():
    from egomod.maps import Site
    from flowplan.closedloop import resolve_scene

    site = Site.load("office")
    scene = resolve_scene(site, "office_dense")
    sim = ClosedLoopSim(scene, site.geometry, seed=0, duration_s=1.0)
    sim.warm_up()
    # The robot 0.7 m from a person (it enters only on a clear spot), then the person's body
    # grows to 0.4 m: 0.7 m < 0.35 + 0.4 m, the bodies overlap.
    a = next(a for a in sim.sim.agents() if a.id in sim.runner.group_of)
    x, y = a.position
    assert sim.add_robot((x + 0.7, y), np.array([[x + 0.7, y], [x + 1.0, y]]))
    assert sim.collision_steps == 0
    a.model.radius = 0.4
    sim.advance()
    assert sim.collision_steps >= 1
    assert sim.runner.our_id[a.id] in sim.collisions


def test_the_robot_waits_for_a_clear_spot_to_enter():
    from egomod.maps import Site
    from flowplan.closedloop import ENTRY_CLEARANCE_M, resolve_scene

    site = Site.load("office")
    sim = ClosedLoopSim(resolve_scene(site, "office_dense"), site.geometry, seed=0,
                        duration_s=1.0)
    sim.warm_up()
    a = next(a for a in sim.sim.agents() if a.id in sim.runner.group_of)
    x, y = a.position
    # 0.6 m: the bodies (0.35 m + the person's) do not overlap, but are not clear by 0.1 m;
    # the social force model would push them apart at several m/s.
    near = ROBOT_RADIUS + a.model.radius + ENTRY_CLEARANCE_M / 2
    assert not sim.add_robot((x + near, y), np.array([[x + near, y], [x + 1.5, y]]))
    assert sim.robot is None


def test_tiny_episode_end_to_end_is_deterministic():
    kw = {"seed": 1, "max_time_s": 3.0}
    a = run_episode("office", "office_sparse", Errand("A", "B"), "ground-truth", **kw)
    b = run_episode("office", "office_sparse", Errand("A", "B"), "ground-truth", **kw)
    assert a.summary == b.summary
    np.testing.assert_array_equal(a.robot, b.robot)
    s = a.summary
    assert s["outcome"] == "timeout" and s["success"] is False  # 10 m in 3 s: a result
    assert s["time_to_goal_s"] is None
    assert len(a.robot) == 31  # 10 Hz over [t0, t0 + 3 s]
    assert 0 < s["path_length_m"] <= 0.8 * 3.0 + 0.1  # never faster than 0.8 m/s
    assert a.robot[0, 0] == pytest.approx(a.plans[0][0])


def test_weights_reach_the_planner_and_the_summary():
    # the weight study's knob: with every flow weight 0 the ground-truth MoD costs nothing
    # extra, so the robot's first path is the shortest path (none's); with the default
    # weights it is another one on this errand
    from flowplan.costmap import CostWeights

    kw = {"seed": 1, "max_time_s": 1.0}
    none = run_episode("office", "office_sparse", Errand("A", "B"), "none", **kw)
    gt = run_episode("office", "office_sparse", Errand("A", "B"), "ground-truth", **kw)
    flat = run_episode("office", "office_sparse", Errand("A", "B"), "ground-truth",
                       weights=CostWeights(w_flow=0.0, w_up=0.0, w_ent=0.0), **kw)
    np.testing.assert_array_equal(flat.plans[0][1], none.plans[0][1])
    p_gt, p_none = gt.plans[0][1], none.plans[0][1]
    assert p_gt.shape != p_none.shape or not np.array_equal(p_gt, p_none)
    assert (flat.summary["w_up"], gt.summary["w_up"]) == (0.0, 4.0)
    with pytest.raises(InvalidArgumentError, match="weights must be CostWeights"):
        run_episode("office", "office_sparse", Errand("A", "B"), "ground-truth",
                    weights={"w_up": 1.0}, **kw)


def test_the_robot_follows_the_grid_path():
    # The any-angle shortcut can graze a door jamb closer than the robot's radius (a body
    # stuck there for the rest of a hospital episode): the robot follows the A* grid path.
    import inspect

    from flowplan.closedloop import base_costmap
    from flowplan.planning import plan

    if "any_angle" not in inspect.signature(plan).parameters:
        pytest.skip("this planner has no any-angle shortcut")
    res = run_episode("office", "office_sparse", Errand("A", "B"), "none", max_time_s=1.0)
    from egomod.maps import Site

    cm = base_costmap(Site.load("office"))
    grid = plan(cm, "A", "B", any_angle=False).path_xy
    assert len(plan(cm, "A", "B").path_xy) < len(grid)  # the shortcut is another path
    np.testing.assert_array_equal(res.plans[0][1], grid)


def test_drive_json_has_the_keys(capsys):
    rc = cli.main(["drive", "--site", "office", "--scene", "office_sparse", "--start", "A",
                   "--goal", "B", "--mod-source", "none", "--seed", "0", "--max-time", "2",
                   "--json"])
    assert rc == 0
    doc = json.loads(capsys.readouterr().out)
    for k in ("success", "time_to_goal_s", "path_length_m", "encounters_0_5m",
              "encounters_1_0m", "encounter_time_0_5m_s", "against_flow_m", "mod_source",
              "seed", "collisions", "outcome"):
        assert k in doc, k
    assert doc["mod_source"] == "none" and doc["seed"] == 0


def test_drive_reaches_a_near_goal_and_writes_rerun(tmp_path, capsys):
    import shutil
    import subprocess

    out = tmp_path / "ep.rrd"
    rc = cli.main(["drive", "--scene", "office_sparse", "--start", "A", "--goal", "5.4,6",
                   "--max-time", "10", "--json", "--rerun", str(out)])
    assert rc == 0
    doc = json.loads(capsys.readouterr().out)
    assert doc["success"] is True and 0 < doc["time_to_goal_s"] < 10
    assert out.stat().st_size > 0
    # the recording brings its layout: one top-down view holding the crowd and the robot
    # (rerun's own heuristics showed neither), beside the summary
    from rerun.chunk import RrdReader

    reader = RrdReader(out)
    (store,) = reader.blueprints()
    queries, names = [], []
    for c in reader.stream(store=store).to_chunks():
        rb = c.to_record_batch()
        for col, acc in (("ViewContents:query", queries), ("ViewBlueprint:display_name", names)):
            if col in rb.schema.names:
                acc.extend(v for row in rb.column(col).to_pylist() for v in row)
    assert {"+ /world/crowd", "+ /world/robot/**", "+ /world/mod/**"} <= set(queries)
    assert "Episode" in names
    exe = shutil.which("rerun")
    if exe is not None:  # the viewer's own loader accepts the file
        r = subprocess.run([exe, "rrd", "verify", str(out)], capture_output=True, text=True,
                           timeout=60, env={"RERUN_ANALYTICS": "0", "PATH": ""})
        assert r.returncode == 0, r.stderr
