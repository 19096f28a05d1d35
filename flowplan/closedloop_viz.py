"""A rerun recording of one closed-loop episode (``flowplan drive --rerun ep.rrd``).

Timeline ``sim_time`` (seconds of simulation time): the map (static), the crowd and the robot
at every recorded frame (10 Hz), the robot's trail, every (re)planned path and the MoD it was
planned on (flow image and direction arrows), replaced at each replan.

The recording carries its blueprint (:func:`blueprint`): one top-down view of everything under
``world/`` (map, MoD, crowd, robot, path) beside the episode's summary. Without it rerun's
heuristics gave the occupancy and the flow image a view each and showed the crowd and the
robot in neither (seen in the web viewer, headless Chromium, rerun 0.41).
"""

from __future__ import annotations

import os
from pathlib import Path

import numpy as np

from egomod.viz import save_rrd_stream
from flowplan import viz
from flowplan.closedloop import ROBOT_RADIUS, EpisodeResult, base_costmap

TIMELINE = "sim_time"


def blueprint(cm):
    """One top-down view of ``world/`` (y up, framed on the map) | the summary."""
    import rerun.blueprint as rrb

    xmin, ymin, xmax, ymax = cm.grid.bounds
    main = rrb.Spatial2DView(
        name="Crowd, robot, path and MoD (top-down)",
        origin="/",  # so that the y-mirror on /world applies inside the view
        contents=["+ /world", "+ /world/map/**", "+ /world/mod/**", "+ /world/crowd",
                  "+ /world/robot/**"],
        visual_bounds=rrb.VisualBounds2D(x_range=[xmin, xmax], y_range=[-ymax, -ymin]))
    summary = rrb.TextDocumentView(name="Episode", origin="/world/summary")
    return rrb.Blueprint(rrb.Horizontal(main, summary, column_shares=[3, 1]),
                         collapse_panels=True)


def log_episode(rec, site, result: EpisodeResult) -> None:
    """Log ``result`` on the recording stream ``rec``."""
    import rerun as rr

    cm = base_costmap(site)
    rec.send_blueprint(blueprint(cm))
    rec.log("world", rr.Transform3D(scale=[1.0, -1.0, 1.0]), static=True)
    rec.log("world/map/occupancy", viz._grid_transform(rr, cm), static=True)
    rec.log("world/map/occupancy", rr.Image(viz.occupancy_rgb(cm), draw_order=-30.0),
            static=True)
    s = result.summary
    rec.log("world/summary", rr.TextDocument(
        "\n".join(f"- **{k}**: {v}" for k, v in s.items()), media_type=rr.MediaType.MARKDOWN),
        static=True)
    for t, path, mod in result.plans:
        rec.set_time(TIMELINE, duration=float(t))
        rec.log("world/robot/plan", rr.LineStrips2D([np.asarray(path)], colors=[(30, 110, 230)],
                                                    radii=0.06, draw_order=10.0))
        if mod is not None:
            mcm = base_costmap(site, mod=mod)
            rec.log("world/mod/flow", viz._grid_transform(rr, mcm))
            rec.log("world/mod/flow", rr.Image(viz._flow_rgba(mcm), draw_order=-25.0))
            origins, vectors, kappa = viz._arrows(mcm)
            rec.log("world/mod/direction", rr.Arrows2D(
                origins=origins, vectors=vectors, colors=viz._kappa_rgb(kappa), radii=0.025,
                draw_order=5.0))
        else:
            rec.log("world/mod/direction", rr.Clear(recursive=False))
            rec.log("world/mod/flow", rr.Clear(recursive=False))
    crowd = result.crowd
    times = np.unique(np.round(result.robot[:, 0], 6)) if len(result.robot) else []
    for k, t in enumerate(times):
        rec.set_time(TIMELINE, duration=float(t))
        rows = crowd[np.abs(crowd[:, 0] - t) < 1e-6]
        rec.log("world/crowd", rr.Points2D(rows[:, 2:4], radii=0.2, colors=(220, 120, 40),
                                           labels=[str(int(i)) for i in rows[:, 1]],
                                           draw_order=15.0))
        rec.log("world/robot/body", rr.Points2D(result.robot[k:k + 1, 1:3], radii=ROBOT_RADIUS,
                                                colors=(20, 160, 60), draw_order=16.0))
        rec.log("world/robot/trail", rr.LineStrips2D([result.robot[:k + 1, 1:3]],
                                                     colors=[(20, 160, 60)], radii=0.03,
                                                     draw_order=12.0))


def save_episode_rrd(path: str | os.PathLike, site, result: EpisodeResult,
                     application_id: str = "flowplan_drive") -> Path:
    """Write the episode's recording to ``path`` (atomically)."""
    import rerun as rr

    from egomod.maps import Site

    site = site if isinstance(site, Site) else Site.load(site)
    rec = rr.RecordingStream(application_id)
    stream = rec.binary_stream()
    log_episode(rec, site, result)
    return save_rrd_stream(rec, stream, path)
