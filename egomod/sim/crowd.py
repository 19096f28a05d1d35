"""Crowds on JuPedSim: run a :class:`~egomod.sim.scene.Scene` and record trajectories.

:func:`simulate` builds one JuPedSim simulation (the scene's model: collision-free speed by
default, or social force; step ``dt_s``, 0.01 s by default) over the site's walkable polygon,
turns the scene into stages and journeys, lets the agents enter at their staggered start times
(or Poisson arrival times), simulates a warm-up and then records every agent at a **fixed
rate** (default 10 Hz, ``record_dt = 0.1`` s) as rows
``(t [s], id, x [m], y [m], vx [m/s], vy [m/s])``.

How the scene maps onto JuPedSim
--------------------------------
* waypoint step → ``WaypointStage``; ``loop`` and ``back_and_forth`` journeys close the cycle
  with a fixed transition back to their first stage, so agents walk forever;
* ``path`` journey → its last waypoint is an ``ExitStage`` (a square of side ``2·distance_m``);
  an agent that leaves is replaced by a new agent of the group at the spawn point, so the head
  count stays constant (steady state);
* queue → ``NotifiableQueueStage``; the head is popped ``service_time_s`` after it reached the
  head of the line;
* waiting set → one single-position ``NotifiableQueueStage`` per position, chosen by a
  least-targeted transition, each popped ``wait_s`` after its agent arrived.
* passage → a group whose journey crosses passages gives **each agent its own journey**,
  built when it enters: every passage becomes a ``WaypointStage`` at the agent's own lateral
  offset, which follows a reflected random walk from one passage to the next (start uniform
  in ``±lateral_spread``, steps of standard deviation ``lateral_drift``). Loops without queues
  or waits are unrolled over as many laps as the run needs, so the offsets keep drifting lap
  after lap; a party's members start from neighbouring offsets;
* Poisson arrivals (``arrival_rate_per_min``) → entry times drawn once per run from the
  group's own generator; an arrival that finds ``count`` agents of its group present turns
  away (``n_balked``);
* standing people → one single-position queue per person, never served. (JuPedSim's own
  ``WaitingSetStage`` releases all its agents at once when deactivated, and moving one agent
  away with ``switch_agent_journey`` does not free its slot — measured on 1.4.2 — so it cannot
  give each agent its own waiting time.)

Determinism
-----------
JuPedSim 1.4.2's collision-free speed and social force models have no randomness; the only
random choices are ours (entry jitter, desired speeds, parties, passage offsets, arrival times),
each drawn from ``numpy.random.default_rng((seed, group, entry number))`` (arrivals:
``(seed, group, 2**31 - 1)``). The same scene, geometry, seed and arguments give
bit-identical trajectories; ids are ours (0, 1, 2, … in order of entry, standing people
first), not JuPedSim's process-wide agent counters. Groups without the new keys (passages,
arrivals, parties) draw exactly what they drew before those keys existed, so the hand-made
scenes run as they did.
"""

from __future__ import annotations

import bisect
import math
from collections.abc import Iterator
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from egomod.errors import ConfigError, InvalidArgumentError
from egomod.sim.scene import (
    PassageStep,
    QueueStep,
    Scene,
    WaitStep,
    WaypointStep,
    _walkable_geometry,
)

COLUMNS = ("t", "id", "x", "y", "vx", "vy")
"""Column names of :attr:`Trajectories.data`."""

DEFAULT_RECORD_DT = 0.1
"""Default recording period [s] (10 Hz)."""

CONTROL_DT = 0.1
"""Period [s] of the scene controller: entries, respawns, queue service and waiting times are
resolved to this (or to the recording period, if shorter)."""

STALL_SPEED = 0.1
"""An agent that is not standing in a queue or at a waiting position and is slower than this
[m/s] counts as stalled (see the ``stats`` of :func:`simulate`)."""

DEFAULT_MIN_PASSAGE = 0.5
"""Passages narrower than this [m] are closed before simulating (see :func:`simulate`)."""

ARRIVE_M = 0.5
"""An agent within this distance [m] of a queue's head position (or of its waiting position)
has arrived: its service (or waiting) time starts."""

MAX_STAGES_PER_AGENT = 400
"""Unrolled per-agent journeys stop adding laps beyond this many stages."""

PARTY_OFFSET_STD = 0.15
"""Standard deviation of a party member's initial passage offset around its leader's."""

_SPAWN_TRIES = 40
_SPAWN_MARGIN = 0.05  # extra clearance [m] beyond JuPedSim's own radius checks
_ARRIVAL_STREAM = 2**31 - 1  # the third key of a group's arrival-time generator


# ---------------------------------------------------------------------- results
@dataclass(frozen=True, eq=False)
class Trajectories:
    """Recorded crowd trajectories.

    Attributes
    ----------
    data : ndarray of float64, shape (N, 6)
        Rows ``(t, id, x, y, vx, vy)``: simulation time [s] (the warm-up included, so the first
        frame is at ``t = warmup_s``), agent id (0, 1, … in order of entry; a respawned agent
        gets a new id), position [m] and velocity [m/s] in the world frame. Sorted by ``t``,
        then ``id``. Read-only.
    record_dt : float
        Recording period [s]: frames are at ``warmup_s + k·record_dt``, ``k = 0 … n − 1``.
    metadata : dict
        JSON-able provenance: ``scene`` (name), ``scene_file``, ``scene_sha256``,
        ``scene_config`` (the resolved scene), ``seed``, ``duration_s``, ``warmup_s``,
        ``record_dt_s``, ``record_rate_hz``, ``dt_s``, ``model``, ``min_passage_m``,
        ``velocity`` (how vx, vy were obtained), ``jupedsim`` (version), ``columns``,
        ``stats`` (see :func:`simulate`).
    """

    data: np.ndarray
    record_dt: float
    metadata: dict[str, Any] = field(default_factory=dict)

    def __post_init__(self) -> None:
        a = np.asarray(self.data, dtype=np.float64)
        if a.ndim != 2 or a.shape[1] != len(COLUMNS):
            raise InvalidArgumentError(f"trajectory data must be (N, 6), got {a.shape}")
        a = np.array(a, copy=True)
        a.setflags(write=False)
        object.__setattr__(self, "data", a)

    def __len__(self) -> int:
        return self.data.shape[0]

    @property
    def times(self) -> np.ndarray:
        """The frame times [s] that hold at least one agent, ascending, shape (F,)."""
        return np.unique(self.data[:, 0])

    @property
    def ids(self) -> np.ndarray:
        """The agent ids present, ascending (int64), shape (A,)."""
        return np.unique(self.data[:, 1]).astype(np.int64)

    @property
    def stats(self) -> dict[str, Any]:
        """Run diagnostics (``metadata["stats"]``): entries, respawns, stalls; see simulate."""
        return self.metadata.get("stats", {})

    def frame(self, t: float) -> np.ndarray:
        """Rows at time ``t`` [s] (within 1e-6 s), shape (n, 6)."""
        return self.data[np.abs(self.data[:, 0] - t) < 1e-6]

    def frames(self) -> Iterator[tuple[float, np.ndarray]]:
        """``(t, rows)`` for every recorded frame in time order."""
        t = self.data[:, 0]
        cuts = np.flatnonzero(np.diff(t) > 1e-9) + 1
        for rows in np.split(self.data, cuts):
            if len(rows):
                yield float(rows[0, 0]), rows

    def track(self, agent_id: int) -> np.ndarray:
        """Rows of one agent in time order, shape (n, 6)."""
        return self.data[self.data[:, 1] == agent_id]


# ---------------------------------------------------------------------- simulation
def simulate(
    scene: Scene,
    geometry,
    *,
    duration_s: float,
    seed: int,
    record_dt: float = DEFAULT_RECORD_DT,
    warmup_s: float | None = None,
    min_passage_m: float = DEFAULT_MIN_PASSAGE,
    progress: bool = False,
) -> Trajectories:
    """Simulate ``scene`` on ``geometry`` with JuPedSim and record the agents at a fixed rate.

    Parameters
    ----------
    scene
        From :func:`egomod.sim.scene.load_scene`.
    geometry
        The walkable area: an :class:`egomod.maps.SiteGeometry` (its ``.walkable``) or a shapely
        Polygon / MultiPolygon in metres. Of a MultiPolygon the largest part is simulated.
    duration_s
        Recorded time after the warm-up [s], > 0. Frames are at
        ``warmup_s + k·record_dt`` for ``k = 0 … round(duration_s / record_dt) − 1``.
    seed
        Seeds every random choice (entry jitter, desired speeds).
    record_dt
        Recording period [s] (default 0.1 s = 10 Hz); a multiple of the scene's ``dt_s``.
    warmup_s
        Simulated time before recording [s]; default the scene's ``warmup_s``.
    min_passage_m
        Gaps in the walkable area narrower than this [m] are closed before simulating (a
        morphological opening by half of it). JuPedSim's router ignores the agents' size and
        would send them through, e.g., the 0.1 m slits between waiting-room chairs, where they
        stick. 0 disables it.
    progress
        Show a ``tqdm`` progress bar over simulated time.

    Returns
    -------
    Trajectories
        ``(t, id, x, y, vx, vy)`` rows. JuPedSim's agent state has no velocity, so it is the
        backward finite difference over one recording period, ``(p(t) − p(t − record_dt)) /
        record_dt`` (robust to the model's step-to-step jitter of an agent pressed against an
        obstacle); 0 in the first frame of an agent that entered during that period.

    Notes
    -----
    ``metadata["stats"]`` says whether the scene ran smoothly: ``n_agents_entered`` (ids handed
    out), ``n_respawned`` (``path`` agents replaced), ``n_deferred_entries`` (entries put off
    because the spawn spot was crowded), ``walking_rows`` (recorded rows of agents not
    standing in a queue or at a waiting position), ``stalled_share`` (the share of those
    slower than :data:`STALL_SPEED`), ``max_stall_s`` (the longest such stall of one agent
    [s]), ``n_balked`` (Poisson arrivals turned away by a full group) and ``n_standing``.
    An agent waiting next to an occupied bed counts as stalled.

    Raises
    ------
    ConfigError
        A scene point outside the walkable area (file, field and point named).
    InvalidArgumentError
        A bad ``duration_s``, ``record_dt``, ``warmup_s`` or ``seed``.
    """
    if isinstance(seed, bool) or not isinstance(seed, (int, np.integer)) or seed < 0:
        raise InvalidArgumentError(f"seed must be a non-negative integer, got {seed!r}")
    for name, v in (("duration_s", duration_s), ("record_dt", record_dt)):
        if not (isinstance(v, (int, float)) and math.isfinite(v) and v > 0):
            raise InvalidArgumentError(f"{name} must be a finite number > 0 s, got {v!r}")
    warmup_s = scene.warmup_s if warmup_s is None else warmup_s
    if not (isinstance(warmup_s, (int, float)) and math.isfinite(warmup_s) and warmup_s >= 0):
        raise InvalidArgumentError(f"warmup_s must be a finite number >= 0 s, got {warmup_s!r}")
    dt = scene.dt_s
    record_every = _steps(record_dt, dt, "record_dt")
    warmup_steps = _steps(warmup_s, dt, "warmup_s", allow_zero=True)
    n_frames = max(1, round(duration_s / record_dt))
    control_every = max(1, min(record_every, round(CONTROL_DT / dt)))

    if not (isinstance(min_passage_m, (int, float)) and math.isfinite(min_passage_m)
            and min_passage_m >= 0):
        raise InvalidArgumentError(f"min_passage_m must be finite and >= 0 m, got "
                                   f"{min_passage_m!r}")
    first_record = warmup_steps
    last_step = first_record + (n_frames - 1) * record_every
    runner = _Runner(scene, simulation_area(geometry, min_passage_m=min_passage_m),
                     seed=int(seed), horizon_s=last_step * dt)
    frames: list[np.ndarray] = []
    bar = None
    if progress:
        from tqdm import tqdm

        bar = tqdm(total=round(last_step * dt, 1), unit="sim s", desc=f"simulate {scene.name}")
    # Positions are sampled at every frame and one period before the first one, so that every
    # frame's velocity is the backward difference over one recording period.
    first_sample = max(0, first_record - record_every)
    step = 0
    prev: dict[int, tuple[float, float]] = {}
    while True:
        if step % control_every == 0:
            runner.control(step * dt)
        if step >= first_sample and (step - first_record) % record_every == 0:
            if step >= first_record:
                frames.append(runner.record(round(step * dt, 9), prev, record_dt))
            prev = runner.positions()
        if step >= last_step:
            break
        nxt = min(
            _next_multiple(step, control_every),
            step + record_every - (step - first_record) % record_every,
            last_step,
        )
        runner.sim.iterate(nxt - step)
        if bar is not None:
            bar.update(round(nxt * dt, 1) - bar.n)
        step = nxt
    if bar is not None:
        bar.close()
    data = np.concatenate(frames) if frames else np.zeros((0, 6))
    import jupedsim

    meta = {
        "source": "egomod.sim.crowd",
        "scene": scene.name,
        "scene_file": scene.source,
        "scene_sha256": scene.sha256,
        "seed": int(seed),
        "duration_s": float(n_frames * record_dt),
        "warmup_s": float(warmup_s),
        "record_dt_s": float(record_dt),
        "record_rate_hz": float(1.0 / record_dt),
        "dt_s": float(dt),
        "model": scene.to_dict()["model"],
        "scene_config": scene.to_dict(),  # resolved: place names replaced by coordinates
        "velocity": "backward difference over one recording period, (p(t) - p(t - dt_r)) / dt_r",
        "min_passage_m": float(min_passage_m),
        "jupedsim": jupedsim.__version__,
        "columns": list(COLUMNS),
        "stats": runner.stats(),
    }
    return Trajectories(data=data, record_dt=float(record_dt), metadata=meta)


def simulation_area(geometry, *, min_passage_m: float = DEFAULT_MIN_PASSAGE):
    """The polygon JuPedSim simulates: the walkable area without passages < ``min_passage_m``.

    ``geometry`` is a :class:`egomod.maps.SiteGeometry` or a shapely (Multi)Polygon [m]. The
    opening (erode, then dilate, by ``min_passage_m / 2`` with mitred corners) closes slits
    and removes slivers; of what remains the largest connected part is returned, because one
    JuPedSim simulation needs one connected walkable area.
    """
    import shapely

    walk = _walkable_geometry(geometry)
    if min_passage_m > 0:
        r = min_passage_m / 2
        walk = walk.buffer(-r, join_style="mitre").buffer(r, join_style="mitre")
        walk = shapely.set_precision(walk, 1e-6)
    if walk.geom_type == "MultiPolygon":
        walk = max(walk.geoms, key=lambda g: g.area)
    if walk.is_empty or walk.geom_type != "Polygon":
        raise InvalidArgumentError(
            f"nothing walkable is left after closing passages narrower than {min_passage_m} m"
        )
    return walk


def _steps(seconds: float, dt: float, name: str, *, allow_zero: bool = False) -> int:
    n = round(seconds / dt)
    if abs(n * dt - seconds) > 1e-9 * max(1.0, seconds) or (n == 0 and not allow_zero):
        raise InvalidArgumentError(
            f"{name} = {seconds} s must be a {'non-negative' if allow_zero else 'positive'} "
            f"multiple of the simulation step dt_s = {dt} s"
        )
    return n


def _next_multiple(step: int, k: int) -> int:
    return (step // k + 1) * k


# ---------------------------------------------------------------------- the runner
@dataclass
class _Seat:
    """Bookkeeping of one queue stage: who is at the head since when, and for how long."""

    stage: Any
    position: tuple[float, float]  # the head position [m]
    service_s: float | None  # None: per-agent wait looked up by journey
    head: int | None = None
    since: float | None = None  # when the head reached the head position [s]
    released: int | None = None


@dataclass
class _GroupState:
    journey_id: int | None  # the shared journey; None when every agent gets its own
    first_stage: int | list[int] | None  # a list: choose the least targeted (a waiting set)
    draws: int = 0  # entry attempts so far: seeds each attempt's generator
    pending: list[float] = field(default_factory=list)  # entry times not yet placed, sorted
    present: int = 0  # agents of the group in the simulation now


class _Runner:
    """One JuPedSim simulation of a scene, with the controller that plays the scene's rules."""

    def __init__(self, scene: Scene, geometry, *, seed: int, horizon_s: float) -> None:
        import jupedsim as jps
        import shapely

        self.scene = scene
        self.seed = seed
        self.horizon_s = horizon_s
        self.jps = jps
        walk = geometry  # already simulation_area()
        scene.check_walkable(walk, note=" simulated (the largest connected part of the "
                                         "walkable area, passages narrower than an agent closed)")
        m = scene.model
        if m.kind == "social_force":
            model = jps.SocialForceModel(body_force=m.body_force, friction=m.friction)
        else:
            model = jps.CollisionFreeSpeedModel(
                strength_neighbor_repulsion=m.strength_neighbor_repulsion,
                range_neighbor_repulsion=m.range_neighbor_repulsion,
                strength_geometry_repulsion=m.strength_geometry_repulsion,
                range_geometry_repulsion=m.range_geometry_repulsion,
            )
        self.sim = jps.Simulation(model=model, geometry=walk, dt=scene.dt_s)
        # Where an agent of each radius may enter: JuPedSim refuses agents within their radius
        # of a wall.
        self._spawn_area: dict[float, Any] = {}
        for g in scene.groups:
            if g.radius_m not in self._spawn_area:
                area = walk.buffer(-(g.radius_m + _SPAWN_MARGIN))
                shapely.prepare(area)
                self._spawn_area[g.radius_m] = area

        # Shared stages: queues and waiting-set seats.
        self.queue_stage: dict[str, int] = {}
        self.seat_stages: dict[str, list[int]] = {}
        self.seats: dict[int, _Seat] = {}
        for q in scene.queues:
            sid = self.sim.add_queue_stage(list(q.positions))
            self.queue_stage[q.name] = sid
            self.seats[sid] = _Seat(self.sim.get_stage(sid), q.positions[0], q.service_time_s)
        for w in scene.waiting_sets:
            ids = [self.sim.add_queue_stage([p]) for p in w.positions]
            self.seat_stages[w.name] = ids
            for sid, p in zip(ids, w.positions, strict=True):
                self.seats[sid] = _Seat(self.sim.get_stage(sid), p, None)
        self.wait_of: dict[tuple[int, int], float] = {}  # (journey, seat stage) → wait [s]
        self.groups: list[_GroupState] = []
        for gi, g in enumerate(scene.groups):
            if g.uses_passages:
                gs = _GroupState(journey_id=None, first_stage=None)
            else:
                jid, first = self._add_journey(g, g.journey.expanded(),
                                               [getattr(s, "point", None)
                                                for s in g.journey.expanded()],
                                               cyclic=g.journey.kind != "path")
                gs = _GroupState(journey_id=jid, first_stage=first)
            if g.arrival_rate_per_min is None:
                gs.pending = [g.start_s + k * g.interval_s for k in range(g.count)]
            else:
                gs.pending = self._poisson_times(gi, g)
            self.groups.append(gs)

        self.our_id: dict[int, int] = {}  # JuPedSim id → our id
        self.group_of: dict[int, int] = {}  # JuPedSim id → group index
        self.next_id = 0
        self.n_respawned = 0
        self.n_deferred = 0
        self.n_balked = 0
        self.stall_since: dict[int, float] = {}
        self.max_stall_s = 0.0
        self.walking_rows = 0
        self.stalled_rows = 0
        self._add_standing(walk)

    # ------------------------------------------------------------------ construction
    def _add_journey(self, g, steps, points, *, cyclic: bool) -> tuple[int, int | list[int]]:
        """Add one journey over ``steps`` (``points[k]``: the position of a waypoint or passage
        step); returns its id and its first stage (a list for a waiting set)."""
        jps = self.jps
        nodes: list[int | list[int]] = []
        for k, s in enumerate(steps):
            if isinstance(s, (WaypointStep, PassageStep)):
                x, y = points[k]
                d = s.distance_m
                if not cyclic and k == len(steps) - 1:
                    sid = self.sim.add_exit_stage([(x - d, y - d), (x + d, y - d),
                                                   (x + d, y + d), (x - d, y + d)])
                else:
                    sid = self.sim.add_waypoint_stage((x, y), d)
                nodes.append(sid)
            elif isinstance(s, QueueStep):
                nodes.append(self.queue_stage[s.queue])
            else:
                nodes.append(list(self.seat_stages[s.waiting_set]))
        flat = [sid for n in nodes for sid in (n if isinstance(n, list) else [n])]
        journey = jps.JourneyDescription(flat)
        for k, node in enumerate(nodes):
            if k == len(nodes) - 1 and not cyclic:
                break  # the exit: no transition
            nxt = nodes[(k + 1) % len(nodes)]
            tr = (jps.Transition.create_least_targeted_transition(nxt) if isinstance(nxt, list)
                  else jps.Transition.create_fixed_transition(nxt))
            for sid in node if isinstance(node, list) else [node]:
                journey.set_transition_for_stage(sid, tr)
        jid = self.sim.add_journey(journey)
        for s, node in zip(steps, nodes, strict=True):
            if isinstance(s, WaitStep):
                wait = s.wait_s
                if wait is None:
                    wait = self.scene.waiting_set(s.waiting_set).wait_s
                for sid in node:
                    self.wait_of[(jid, sid)] = wait
        return jid, nodes[0]

    def _agent_journey(self, g, rng: np.random.Generator, offset: float, speed: float,
                       t: float, first: int = 0) -> tuple[int, int | list[int]]:
        """The own journey of one agent of a group that crosses passages.

        Passage points follow the agent's offset, a reflected random walk started at
        ``offset``; a loop without queues or waits is unrolled over the laps the rest of the run
        needs at ``speed`` (capped at :data:`MAX_STAGES_PER_AGENT` stages). A cyclic journey
        starts at step ``first`` of its period.
        """
        period = list(g.journey.expanded())
        period = period[first:] + period[:first]
        cyclic = g.journey.kind != "path"
        laps = 1
        if cyclic and not any(isinstance(s, (QueueStep, WaitStep)) for s in period):
            centres = [s.midpoint if isinstance(s, PassageStep) else s.point for s in period]
            ring = centres[1:] + centres[:1]
            lap_m = sum(math.dist(a, b) for a, b in zip(centres, ring, strict=True))
            need = math.ceil(max(self.horizon_s - t, 0.0) * speed / max(lap_m, 1e-6)) + 1
            laps = max(1, min(need, MAX_STAGES_PER_AGENT // len(period)))
        steps = period * laps
        points: list[tuple[float, float] | None] = []
        u = offset
        for s in steps:
            if isinstance(s, PassageStep):
                points.append(s.point(u))
                u = _reflect(u + rng.normal(0.0, g.lateral_drift)) if g.lateral_drift else u
            else:
                points.append(getattr(s, "point", None))
        return self._add_journey(g, steps, points, cyclic=cyclic)

    def _poisson_times(self, gi: int, g) -> list[float]:
        """Arrival times [s] of a Poisson group over the run, from its own generator."""
        rng = np.random.default_rng((self.seed, gi, _ARRIVAL_STREAM))
        mean_gap = 60.0 / g.arrival_rate_per_min
        times, t = [], g.start_s
        while t <= self.horizon_s:
            times.append(t)
            t += float(rng.exponential(mean_gap))
        return times

    def _add_standing(self, walk) -> None:
        """Place the scene's standing people: each holds a never-served one-place queue."""
        for k, p in enumerate(self.scene.standing):
            sid = self.sim.add_queue_stage([p])
            self.seats[sid] = _Seat(self.sim.get_stage(sid), p, math.inf)
            jid = self.sim.add_journey(self.jps.JourneyDescription([sid]))
            try:
                aid = self.sim.add_agent(self._agent_parameters(
                    position=p, journey_id=jid, stage_id=sid, desired_speed=0.5, radius=0.2,
                    time_gap=1.0))
            except RuntimeError as exc:  # JuPedSim: too close to a wall or to another person
                raise ConfigError(f"{self.scene.source or self.scene.name}: standing[{k}]: "
                                  f"cannot place a person at {p}: {exc}") from None
            self.our_id[aid] = self.next_id
            self.next_id += 1

    # ------------------------------------------------------------------ control
    def control(self, t: float) -> None:
        """Entries and respawns due at ``t`` [s], queue and seat service, stall bookkeeping."""
        present = {a.id for a in self.sim.agents()}
        for jid in [j for j in self.group_of if j not in present]:  # reached a path's exit
            gi = self.group_of.pop(jid)
            del self.our_id[jid]
            self.stall_since.pop(jid, None)
            self.groups[gi].present -= 1
            if self.scene.groups[gi].arrival_rate_per_min is None:
                bisect.insort(self.groups[gi].pending, t)
                self.n_respawned += 1
        for gi, gs in enumerate(self.groups):
            while gs.pending and gs.pending[0] <= t + 1e-9:
                if not self._enter(gi, gs, t):
                    self.n_deferred += 1
                    break  # the entry is crowded: try again at the next tick
        for sid, seat in self.seats.items():
            enq = seat.stage.enqueued()
            head = enq[0] if enq else None
            if head is None:
                seat.head = seat.released = seat.since = None
                continue
            if head == seat.released:
                continue  # popped, leaves at the next iteration
            if head != seat.head:
                seat.head, seat.since, seat.released = head, None, None
            if seat.since is None:
                # JuPedSim enqueues an agent while it still walks up; the clock starts when
                # it stands at the head position.
                x, y = self.sim.agent(head).position
                if math.hypot(x - seat.position[0], y - seat.position[1]) <= ARRIVE_M:
                    seat.since = t
                continue
            need = seat.service_s
            if need is None:
                need = self.wait_of[(self.sim.agent(head).journey_id, sid)]
            if t - seat.since >= need - 1e-9:
                seat.stage.pop(1)
                seat.released, seat.head, seat.since = head, None, None

    def _enter(self, gi: int, gs: _GroupState, t: float) -> bool:
        """Let the party due first in group ``gi`` enter near its spawn point.

        Pops the pending entries the party used. False if not even its first member found
        room now (the entry stays pending); a Poisson party that finds the group full turns
        away (popped, counted in ``n_balked``).
        """
        g = self.scene.groups[gi]
        rng = np.random.default_rng((self.seed, gi, gs.draws))
        gs.draws += 1
        # The draw order of a plain group (speed, then spawn tries) is the one it always had.
        speed = float(rng.normal(g.speed.mean, g.speed.std)) if g.speed.std > 0 else g.speed.mean
        lo = max(0.2, g.speed.mean - 2 * g.speed.std)
        speed = float(np.clip(speed, lo, max(lo, g.speed.mean + 2 * g.speed.std)))
        size = 1
        if g.party_size[1] > 1:
            size = int(rng.integers(g.party_size[0], g.party_size[1] + 1))
        poisson = g.arrival_rate_per_min is not None
        turned = 0  # members of a Poisson party for whom the group is full
        if poisson:
            room = g.count - gs.present
            if room <= 0:
                gs.pending.pop(0)
                self.n_balked += size
                return True
            turned, size = max(0, size - room), min(size, room)
        else:
            size = min(size, len(gs.pending))
        offset = 0.0
        if g.uses_passages:
            offset = float(rng.uniform(-g.lateral_spread, g.lateral_spread))
        centre, first = g.spawn, 0
        if g.spawn_along_journey:
            centre, first = _point_along(g.journey.expanded(), float(rng.random()))
        entered = 0
        for member in range(size):
            pos = self._spawn_position(g, rng, centre)
            if pos is None:
                break
            u = offset if member == 0 else _reflect(offset + rng.normal(0.0, PARTY_OFFSET_STD))
            if g.uses_passages:
                jid, stage = self._agent_journey(g, rng, u, speed, t, first)
            else:
                jid, stage = gs.journey_id, gs.first_stage
            if isinstance(stage, list):  # a waiting set first: the least targeted seat
                stage = min(stage, key=lambda s: self.seats[s].stage.count_targeting())
            aid = self.sim.add_agent(self._agent_parameters(
                position=pos, journey_id=jid, stage_id=stage, desired_speed=speed,
                radius=g.radius_m, time_gap=g.time_gap_s,
            ))
            self.our_id[aid] = self.next_id
            self.group_of[aid] = gi
            self.next_id += 1
            gs.present += 1
            entered += 1
        if poisson:
            if entered:  # the arrival happened; members who found no spot now are lost
                gs.pending.pop(0)
                self.n_balked += turned + size - entered
        else:
            del gs.pending[:entered]
        return entered > 0

    def _agent_parameters(self, *, position, journey_id, stage_id, desired_speed, radius,
                          time_gap):
        """JuPedSim agent parameters of the scene's model (``time_gap``: CFSM only)."""
        m = self.scene.model
        if m.kind == "social_force":
            return self.jps.SocialForceModelAgentParameters(
                position=position, journey_id=journey_id, stage_id=stage_id,
                desired_speed=desired_speed, radius=radius, mass=m.mass_kg,
                reaction_time=m.reaction_time_s, agent_scale=m.agent_scale,
                obstacle_scale=m.obstacle_scale, force_distance=m.force_distance_m)
        return self.jps.CollisionFreeSpeedModelAgentParameters(
            position=position, journey_id=journey_id, stage_id=stage_id,
            desired_speed=desired_speed, radius=radius, time_gap=time_gap)

    def _spawn_position(self, g, rng: np.random.Generator,
                        centre: tuple[float, float]) -> tuple[float, float] | None:
        """A free spot in the jitter disc round ``centre``, or None."""
        import shapely

        others = np.array([a.position for a in self.sim.agents()]).reshape(-1, 2)
        area = self._spawn_area[g.radius_m]
        for k in range(_SPAWN_TRIES):
            # Uniform in the jitter disc; each failed try widens the search by 0.1 m.
            r = g.spawn_jitter_m * math.sqrt(rng.random()) + 0.1 * k
            a = rng.random() * 2 * math.pi
            p = (centre[0] + r * math.cos(a), centre[1] + r * math.sin(a))
            if not area.contains(shapely.Point(p)):
                continue
            if len(others) and np.min(np.hypot(*(others - p).T)) < 2 * g.radius_m + 0.2:
                continue
            return p
        return None

    # ------------------------------------------------------------------ recording
    def positions(self) -> dict[int, tuple[float, float]]:
        return {a.id: a.position for a in self.sim.agents()}

    def record(self, t: float, prev: dict[int, tuple[float, float]], period: float) -> np.ndarray:
        rows = []
        waiting = {i for seat in self.seats.values() for i in seat.stage.enqueued()}
        for a in self.sim.agents():
            if a.id not in self.our_id:  # a body the scene does not own (a robot): not a person
                continue
            x, y = a.position
            px, py = prev.get(a.id, (x, y))
            vx, vy = (x - px) / period, (y - py) / period
            rows.append((t, self.our_id[a.id], x, y, vx, vy))
            if a.id in prev and a.id not in waiting:  # (a first frame has no velocity)
                self.walking_rows += 1
                if math.hypot(vx, vy) < STALL_SPEED:
                    self.stalled_rows += 1
                    since = self.stall_since.setdefault(a.id, t)
                    self.max_stall_s = max(self.max_stall_s, t - since + period)
                else:
                    self.stall_since.pop(a.id, None)
            else:
                self.stall_since.pop(a.id, None)
        if not rows:
            return np.zeros((0, 6))
        arr = np.array(rows, dtype=np.float64)
        return arr[np.argsort(arr[:, 1], kind="stable")]

    def stats(self) -> dict[str, Any]:
        """Diagnostics of the run (JSON-able).

        ``n_agents_entered`` (ids handed out), ``n_respawned`` (path agents replaced),
        ``n_deferred_entries`` (entries postponed because the spawn spot was crowded),
        ``walking_rows`` (recorded rows of agents not standing in a queue or at a waiting
        position, i.e. that should be walking),
        ``stalled_share`` (of those, the share slower than :data:`STALL_SPEED`), and
        ``max_stall_s`` (the longest run of such frames of one agent, times the period).
        """
        return {
            "n_agents_entered": self.next_id,
            "n_respawned": self.n_respawned,
            "n_deferred_entries": self.n_deferred,
            "walking_rows": self.walking_rows,
            "stalled_share": self.stalled_rows / self.walking_rows if self.walking_rows else 0.0,
            "max_stall_s": round(self.max_stall_s, 6),
            "n_balked": self.n_balked,
            "n_standing": len(self.scene.standing),
        }


def _reflect(u: float) -> float:
    """``u`` reflected into [−1, 1] (a random walk's step off an edge bounces back)."""
    u = (u + 1.0) % 4.0 - 1.0  # period 4: [−1, 3)
    return 2.0 - u if u > 1.0 else u


def _point_along(steps, fraction: float) -> tuple[tuple[float, float], int]:
    """The point at ``fraction`` of the closed centre line through ``steps`` (passage
    midpoints, waypoints, first queue or seat positions are not used: loops through passages
    only) and the index of the step walked to next."""
    centres = [s.midpoint if isinstance(s, PassageStep) else s.point for s in steps]
    legs = [math.dist(a, b) for a, b in zip(centres, centres[1:] + centres[:1], strict=True)]
    target = fraction * sum(legs)
    for k, leg in enumerate(legs):
        if target <= leg or k == len(legs) - 1:
            w = min(target / leg, 1.0) if leg > 0 else 0.0
            (x0, y0), (x1, y1) = centres[k], centres[(k + 1) % len(centres)]
            return (x0 + w * (x1 - x0), y0 + w * (y1 - y0)), (k + 1) % len(centres)
        target -= leg
    raise AssertionError("unreachable")
