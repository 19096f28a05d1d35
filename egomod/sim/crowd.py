"""Crowds on JuPedSim: run a :class:`~egomod.sim.scene.Scene` and record trajectories.

:func:`simulate` builds one JuPedSim simulation (collision-free speed model, step ``dt_s``,
0.01 s by default) over the site's walkable polygon, turns the scene into stages and journeys,
lets the agents enter at their staggered start times, simulates a warm-up and then records every
agent at a **fixed rate** (default 10 Hz, ``record_dt = 0.1`` s) as rows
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
  least-targeted transition, each popped ``wait_s`` after its agent arrived. (JuPedSim's own
  ``WaitingSetStage`` releases all its agents at once when deactivated, and moving one agent
  away with ``switch_agent_journey`` does not free its slot — measured on 1.4.2 — so it cannot
  give each agent its own waiting time.)

Determinism
-----------
JuPedSim 1.4.2's collision-free speed model has no randomness; the only random choices are
ours (entry jitter, desired speeds), each drawn from ``numpy.random.default_rng((seed, group,
entry number))``. The same scene, geometry, seed and arguments give bit-identical trajectories;
ids are ours (0, 1, 2, … in order of entry), not JuPedSim's process-wide agent counters.
"""

from __future__ import annotations

import bisect
import math
from collections.abc import Iterator
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from egomod.errors import InvalidArgumentError
from egomod.sim.scene import QueueStep, Scene, WaitStep, WaypointStep, _walkable_geometry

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

_SPAWN_TRIES = 40
_SPAWN_MARGIN = 0.05  # extra clearance [m] beyond JuPedSim's own radius checks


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
    slower than :data:`STALL_SPEED`) and ``max_stall_s`` (the longest such stall of one agent
    [s]). An agent waiting next to an occupied bed counts as stalled.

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
    runner = _Runner(scene, simulation_area(geometry, min_passage_m=min_passage_m),
                     seed=int(seed))
    frames: list[np.ndarray] = []
    first_record = warmup_steps
    last_step = first_record + (n_frames - 1) * record_every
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
    journey_id: int
    first_stage: int | list[int]  # a list: choose the least targeted (a waiting set)
    draws: int = 0  # entry attempts so far: seeds each attempt's generator
    pending: list[float] = field(default_factory=list)  # entry times not yet placed, sorted


class _Runner:
    """One JuPedSim simulation of a scene, with the controller that plays the scene's rules."""

    def __init__(self, scene: Scene, geometry, *, seed: int) -> None:
        import jupedsim as jps
        import shapely

        self.scene = scene
        self.seed = seed
        self.jps = jps
        walk = geometry  # already simulation_area()
        scene.check_walkable(walk, note=" simulated (the largest connected part of the "
                                         "walkable area, passages narrower than an agent closed)")
        m = scene.model
        self.sim = jps.Simulation(
            model=jps.CollisionFreeSpeedModel(
                strength_neighbor_repulsion=m.strength_neighbor_repulsion,
                range_neighbor_repulsion=m.range_neighbor_repulsion,
                strength_geometry_repulsion=m.strength_geometry_repulsion,
                range_geometry_repulsion=m.range_geometry_repulsion,
            ),
            geometry=walk,
            dt=scene.dt_s,
        )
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
        self.groups: list[_GroupState] = [self._add_journey(g) for g in scene.groups]
        for gs, g in zip(self.groups, scene.groups, strict=True):
            gs.pending = [g.start_s + k * g.interval_s for k in range(g.count)]

        self.our_id: dict[int, int] = {}  # JuPedSim id → our id
        self.group_of: dict[int, int] = {}  # JuPedSim id → group index
        self.next_id = 0
        self.n_respawned = 0
        self.n_deferred = 0
        self.stall_since: dict[int, float] = {}
        self.max_stall_s = 0.0
        self.walking_rows = 0
        self.stalled_rows = 0

    # ------------------------------------------------------------------ construction
    def _add_journey(self, g) -> _GroupState:
        jps = self.jps
        steps = g.journey.expanded()
        nodes: list[int | list[int]] = []
        for k, s in enumerate(steps):
            if isinstance(s, WaypointStep):
                last = k == len(steps) - 1
                if g.journey.kind == "path" and last:
                    x, y = s.point
                    d = s.distance_m
                    sid = self.sim.add_exit_stage([(x - d, y - d), (x + d, y - d),
                                                   (x + d, y + d), (x - d, y + d)])
                else:
                    sid = self.sim.add_waypoint_stage(s.point, s.distance_m)
                nodes.append(sid)
            elif isinstance(s, QueueStep):
                nodes.append(self.queue_stage[s.queue])
            else:
                nodes.append(list(self.seat_stages[s.waiting_set]))
        flat = [sid for n in nodes for sid in (n if isinstance(n, list) else [n])]
        journey = jps.JourneyDescription(flat)
        cyclic = g.journey.kind != "path"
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
        return _GroupState(journey_id=jid, first_stage=nodes[0])

    # ------------------------------------------------------------------ control
    def control(self, t: float) -> None:
        """Entries and respawns due at ``t`` [s], queue and seat service, stall bookkeeping."""
        present = {a.id for a in self.sim.agents()}
        for jid in [j for j in self.our_id if j not in present]:  # reached a path's exit
            gi = self.group_of.pop(jid)
            del self.our_id[jid]
            self.stall_since.pop(jid, None)
            bisect.insort(self.groups[gi].pending, t)
            self.n_respawned += 1
        for gi, gs in enumerate(self.groups):
            while gs.pending and gs.pending[0] <= t + 1e-9:
                if not self._enter(gi, gs):
                    self.n_deferred += 1
                    break  # the entry is crowded: try again at the next tick
                gs.pending.pop(0)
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

    def _enter(self, gi: int, gs: _GroupState) -> bool:
        """Place one agent of group ``gi`` near its spawn point; False if no room now."""
        import shapely

        g = self.scene.groups[gi]
        rng = np.random.default_rng((self.seed, gi, gs.draws))
        gs.draws += 1
        speed = float(rng.normal(g.speed.mean, g.speed.std)) if g.speed.std > 0 else g.speed.mean
        lo = max(0.2, g.speed.mean - 2 * g.speed.std)
        speed = float(np.clip(speed, lo, max(lo, g.speed.mean + 2 * g.speed.std)))
        others = np.array([a.position for a in self.sim.agents()]).reshape(-1, 2)
        area = self._spawn_area[g.radius_m]
        pos = None
        for k in range(_SPAWN_TRIES):
            # Uniform in the jitter disc; each failed try widens the search by 0.1 m.
            r = g.spawn_jitter_m * math.sqrt(rng.random()) + 0.1 * k
            a = rng.random() * 2 * math.pi
            p = (g.spawn[0] + r * math.cos(a), g.spawn[1] + r * math.sin(a))
            if not area.contains(shapely.Point(p)):
                continue
            if len(others) and np.min(np.hypot(*(others - p).T)) < 2 * g.radius_m + 0.2:
                continue
            pos = p
            break
        if pos is None:
            return False
        stage = gs.first_stage
        if isinstance(stage, list):  # a waiting set first: the least targeted seat
            stage = min(stage, key=lambda s: self.seats[s].stage.count_targeting())
        jid = self.sim.add_agent(self.jps.CollisionFreeSpeedModelAgentParameters(
            position=pos, journey_id=gs.journey_id, stage_id=stage, desired_speed=speed,
            radius=g.radius_m, time_gap=g.time_gap_s,
        ))
        self.our_id[jid] = self.next_id
        self.group_of[jid] = gi
        self.next_id += 1
        return True

    # ------------------------------------------------------------------ recording
    def positions(self) -> dict[int, tuple[float, float]]:
        return {a.id: a.position for a in self.sim.agents()}

    def record(self, t: float, prev: dict[int, tuple[float, float]], period: float) -> np.ndarray:
        rows = []
        waiting = {i for seat in self.seats.values() for i in seat.stage.enqueued()}
        for a in self.sim.agents():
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
        }
