"""Crowd scenes as data: ``maps/<site>/scenes/*.yaml`` loaded into frozen dataclasses.

A scene says *who walks where*: agent groups, each with a count, a desired-speed distribution,
staggered start times (or Poisson arrivals) and a journey (a loop, a back-and-forth walk or a
one-way path through waypoints and *passages*), plus named queues (a reception desk served one
agent every N seconds), named waiting sets (beds, chairs, a spot where a party stops to chat:
each agent stays ``wait_s`` seconds) and people who stand still. :func:`egomod.sim.crowd.
simulate` turns a :class:`Scene` into JuPedSim stages and journeys. The full schema, with units
and defaults, is in ``docs/simulation.md``; in short::

    description: free text                      # optional
    dt_s: 0.01                                  # JuPedSim step [s]
    warmup_s: 60                                # simulated before recording starts [s]
    model: {kind: collision_free_speed, strength_neighbor_repulsion: 8.0, ...}
    queues:
      reception: {positions: [desk, [3.0, 4.2], [3.0, 4.8]], service_time_s: 15}
    waiting_sets:
      waiting_area: {positions: [[1, 1], [1.6, 1]], wait_s: 30}
      chat: {around: [6, 2], count: 3, radius_m: 0.6, wait_s: 20}   # a ring of positions
    standing: [[4.0, 1.2], [4.6, 1.3]]          # people who stand still all along
    groups:
      - name: patients
        count: 4                                # head count (with arrivals: the cap)
        speed: {mean: 1.1, std: 0.15}           # [m/s], drawn per agent
        start_s: 0                              # first agent enters at this time [s]
        interval_s: 4                           # then one more every interval_s [s]
        arrival_rate_per_min: 6                 # or: Poisson arrivals (path journeys)
        party_size: [1, 3]                      # enter and walk in parties of 1-3
        lateral_spread: 0.8                     # passage offsets: initial spread, in [0, 1]
        lateral_drift: 0.2                      # and their change from passage to passage
        spawn: entrance                         # default: the journey's first point
        journey:
          kind: loop                            # loop | back_and_forth | path
          steps: [entrance, {passage: [[0, 3], [2.4, 3]]}, {queue: reception},
                  {wait: waiting_area}, ward_1]

A *point* is a place name from the site's ``places.yaml`` or ``[x, y]`` in metres (world frame).
A *passage* is a segment across a corridor or a door: every agent crosses it at its own lateral
offset, which drifts slowly from one passage to the next, so streams have the width of the
corridor instead of the width of one waypoint.
Every error is a :class:`~egomod.errors.ConfigError` whose message starts with the file and the
field path, e.g. ``office_base.yaml: groups[1].journey.kind: ...``.
"""

from __future__ import annotations

import hashlib
import math
import os
from collections.abc import Mapping
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import yaml

from egomod.config import safe_load_unique
from egomod.errors import ConfigError
from egomod.io import one_line
from egomod.sim.yaml_reader import FieldReader, Point

MODEL_KINDS = ("collision_free_speed", "social_force")
"""Operational models a scene may name: JuPedSim's ``CollisionFreeSpeedModel`` (Tordeux et al.
2016; the default, first-order: agents choose a direction and a speed) and ``SocialForceModel``
(Helbing & Molnár 1995: second-order, with inertia; counter-flows through doors resolve by
pushing past instead of locking, and paths wobble as real ones do)."""

JOURNEY_KINDS = ("loop", "back_and_forth", "path")
"""``loop``: steps in order, then back to the first, forever. ``back_and_forth``: steps in
order, then in reverse, forever. ``path``: steps once; at the last waypoint the agent leaves
and a fresh agent of the group enters at the spawn point (constant head count)."""

DEFAULT_WAYPOINT_DISTANCE_M = 0.5
"""A waypoint counts as reached within this distance [m] (JuPedSim's waypoint ``distance``)."""

DEFAULT_PASSAGE_DISTANCE_M = 0.4
"""An agent's point on a passage counts as reached within this distance [m]."""

DEFAULT_PASSAGE_MARGIN_M = 0.3
"""Agents cross a passage at least this far [m] from its two ends (the walls it spans)."""

DEFAULT_LATERAL_SPREAD = 0.8
"""Initial passage offsets are uniform in ``±lateral_spread`` (a fraction of the usable
half-width of a passage)."""

DEFAULT_LATERAL_DRIFT = 0.2
"""Standard deviation of the change of an agent's offset from one passage to the next."""


# ---------------------------------------------------------------------- dataclasses
@dataclass(frozen=True)
class ModelParams:
    """The pedestrian model and its parameters (defaults: JuPedSim 1.4.2's).

    Attributes
    ----------
    kind : str
        One of :data:`MODEL_KINDS`; only that model's parameters below may be given.
    strength_neighbor_repulsion : float
        ``collision_free_speed``: strength of the repulsion from neighbours [m] (8.0).
    range_neighbor_repulsion : float
        ``collision_free_speed``: range of the repulsion from neighbours [m] (0.1).
    strength_geometry_repulsion : float
        ``collision_free_speed``: strength of the repulsion from walls [m] (5.0).
    range_geometry_repulsion : float
        ``collision_free_speed``: range of the repulsion from walls [m] (0.02).
    body_force, friction : float
        ``social_force``: body force and friction coefficients of contacts [kg/s²]
        (120000, 240000).
    mass_kg : float
        ``social_force``: agent mass [kg] (80).
    reaction_time_s : float
        ``social_force``: relaxation time towards the desired velocity [s] (0.5).
    agent_scale, obstacle_scale : float
        ``social_force``: strength of the repulsion from agents and from walls [N] (2000).
    force_distance_m : float
        ``social_force``: range of those repulsions [m] (0.08).
    """

    kind: str = "collision_free_speed"
    strength_neighbor_repulsion: float = 8.0
    range_neighbor_repulsion: float = 0.1
    strength_geometry_repulsion: float = 5.0
    range_geometry_repulsion: float = 0.02
    body_force: float = 120000.0
    friction: float = 240000.0
    mass_kg: float = 80.0
    reaction_time_s: float = 0.5
    agent_scale: float = 2000.0
    obstacle_scale: float = 2000.0
    force_distance_m: float = 0.08

    def keys(self) -> tuple[str, ...]:
        """The parameter names of this model's kind (``kind`` first)."""
        return MODEL_KEYS[self.kind]

    def to_dict(self) -> dict[str, Any]:
        """``kind`` and this kind's parameters."""
        return {k: getattr(self, k) for k in self.keys()}


@dataclass(frozen=True)
class Speed:
    """Desired-speed distribution of a group: normal, clipped to ``mean ± 2·std`` and ≥ 0.2.

    Attributes
    ----------
    mean : float
        Mean desired speed [m/s], > 0.
    std : float
        Standard deviation [m/s], ≥ 0 (0: every agent walks at ``mean``).
    """

    mean: float
    std: float = 0.0


@dataclass(frozen=True)
class WaypointStep:
    """Walk to ``point`` [m]; reached within ``distance_m`` [m]."""

    point: Point
    distance_m: float = DEFAULT_WAYPOINT_DISTANCE_M
    field: str = ""


@dataclass(frozen=True)
class QueueStep:
    """Join the named queue (:class:`Queue`) and leave it when served."""

    queue: str
    field: str = ""


@dataclass(frozen=True)
class WaitStep:
    """Take a free position of the named waiting set and stay ``wait_s`` [s] (None: the set's)."""

    waiting_set: str
    wait_s: float | None = None
    field: str = ""


@dataclass(frozen=True)
class PassageStep:
    """Walk through a passage: the segment ``a → b`` [m] across a corridor or a door.

    Each agent crosses it at its own lateral offset ``u ∈ [−1, 1]``: at
    :meth:`point` ``(u) = m + u·w·(b − a)/|b − a|``, with ``m`` the segment's midpoint and
    ``w = |b − a|/2 − margin_m`` its usable half-width, so ``u = ±1`` keeps ``margin_m`` from
    the walls at the ends. The point counts as reached within ``distance_m``.
    """

    a: Point
    b: Point
    distance_m: float = DEFAULT_PASSAGE_DISTANCE_M
    margin_m: float = DEFAULT_PASSAGE_MARGIN_M
    field: str = ""

    @property
    def midpoint(self) -> Point:
        """The centre of the segment [m]."""
        return ((self.a[0] + self.b[0]) / 2, (self.a[1] + self.b[1]) / 2)

    @property
    def half_width(self) -> float:
        """The usable half-width ``|b − a|/2 − margin_m`` [m] (> 0 for a valid passage)."""
        return math.dist(self.a, self.b) / 2 - self.margin_m

    def point(self, offset: float) -> Point:
        """The crossing point at lateral offset ``offset`` in [−1, 1] [m]."""
        length = math.dist(self.a, self.b)
        ux, uy = (self.b[0] - self.a[0]) / length, (self.b[1] - self.a[1]) / length
        mx, my = self.midpoint
        w = offset * self.half_width
        return (mx + w * ux, my + w * uy)


Step = WaypointStep | PassageStep | QueueStep | WaitStep


@dataclass(frozen=True)
class Queue:
    """A service line (JuPedSim ``NotifiableQueueStage``).

    Attributes
    ----------
    name : str
    positions : tuple of (x, y)
        Waiting positions [m], the head of the queue first. Extra agents wait at the last one.
    service_time_s : float
        The agent at the head is released ``service_time_s`` seconds after it got there (> 0).
    """

    name: str
    positions: tuple[Point, ...]
    service_time_s: float
    field: str = ""


@dataclass(frozen=True)
class WaitingSet:
    """Positions where agents stay a while (beds, chairs), each holding one agent at a time.

    Attributes
    ----------
    name : str
    positions : tuple of (x, y)
        The places to wait [m]; an arriving agent takes the one with the fewest agents heading
        for it (the first on a tie).
    wait_s : float
        How long an agent stays once it has reached its position [s] (> 0); a
        :class:`WaitStep` may override it.
    """

    name: str
    positions: tuple[Point, ...]
    wait_s: float
    field: str = ""


@dataclass(frozen=True)
class Journey:
    """What the agents of a group do: ``kind`` (see :data:`JOURNEY_KINDS`) over ``steps``."""

    kind: str
    steps: tuple[Step, ...]

    def expanded(self) -> tuple[Step, ...]:
        """The steps in walking order of one period (``back_and_forth`` adds the way back)."""
        if self.kind == "back_and_forth":
            return self.steps + tuple(reversed(self.steps[1:-1]))
        return self.steps


@dataclass(frozen=True)
class Group:
    """A group of identical-behaving agents.

    Attributes
    ----------
    name : str
        Unique within the scene.
    count : int
        Number of agents (≥ 1), kept constant (``path`` journeys respawn).
    journey : Journey
    speed : Speed
        Desired speed [m/s].
    radius_m : float
        Agent radius [m] (default 0.2).
    time_gap_s : float
        CFSM time gap [s] (default 1.0): how fast an agent closes a gap to the one ahead.
    start_s : float
        Simulation time of the first agent's entry [s] (default 0).
    interval_s : float
        Time between the entries of successive agents [s] (default 2.0).
    spawn : (x, y)
        Where agents enter [m] (default: the first point of the journey).
    spawn_jitter_m : float
        Agents enter uniformly within this radius of ``spawn`` [m] (default 0.5).
    arrival_rate_per_min : float or None
        Poisson arrivals: parties enter at exponentially distributed intervals of mean
        ``60 / rate`` seconds from ``start_s`` on, and ``count`` is the most agents of the
        group present at once (an arrival that finds the group full turns away). ``path``
        journeys only. None (default): ``count`` agents at ``start_s + k·interval_s``.
    party_size : (int, int)
        Agents enter in parties of a size drawn uniformly from ``[min, max]`` (default
        ``(1, 1)``); a party's members share one desired speed and neighbouring passage
        offsets, so they walk together.
    lateral_spread : float
        Initial passage offset uniform in ``±lateral_spread``, in [0, 1] (default 0.8).
    lateral_drift : float
        Standard deviation of an agent's offset change from one passage to the next (default
        0.2); offsets are reflected into [−1, 1].
    spawn_along_journey : bool
        Agents enter at a random point along the journey's centre line (uniform by length)
        and walk on from there, instead of at ``spawn`` (default False). Loops and
        back-and-forth journeys through passages only: a long loop is populated at once, with
        no warm-up lap.
    """

    name: str
    count: int
    journey: Journey
    speed: Speed
    radius_m: float = 0.2
    time_gap_s: float = 1.0
    start_s: float = 0.0
    interval_s: float = 2.0
    spawn: Point = (0.0, 0.0)
    spawn_jitter_m: float = 0.5
    arrival_rate_per_min: float | None = None
    party_size: tuple[int, int] = (1, 1)
    lateral_spread: float = DEFAULT_LATERAL_SPREAD
    lateral_drift: float = DEFAULT_LATERAL_DRIFT
    spawn_along_journey: bool = False
    field: str = ""

    @property
    def uses_passages(self) -> bool:
        """True when the journey crosses a passage (each agent then has its own journey)."""
        return any(isinstance(s, PassageStep) for s in self.journey.steps)


@dataclass(frozen=True)
class Scene:
    """A crowd scene: groups, shared queues and waiting sets, model parameters.

    Attributes
    ----------
    name : str
        The file stem (``office_base``).
    groups : tuple of Group
    queues : tuple of Queue
    waiting_sets : tuple of WaitingSet
    standing : tuple of (x, y)
        Positions [m] of people who stand still the whole time (talking in a corridor,
        reading a notice board); the others walk round them.
    model : ModelParams
    dt_s : float
        JuPedSim iteration step [s] (default 0.01, the library's recommended value).
    warmup_s : float
        Simulated time before recording starts [s] (default 60), so that recordings begin from
        a populated steady state.
    description : str
    source : str or None
        The file the scene came from (``None`` for a scene built from a dict).
    sha256 : str or None
        SHA-256 of that file's bytes, for provenance.
    """

    name: str
    groups: tuple[Group, ...]
    queues: tuple[Queue, ...] = ()
    waiting_sets: tuple[WaitingSet, ...] = ()
    standing: tuple[Point, ...] = ()
    model: ModelParams = field(default_factory=ModelParams)
    dt_s: float = 0.01
    warmup_s: float = 60.0
    description: str = ""
    source: str | None = None
    sha256: str | None = None

    @property
    def n_agents(self) -> int:
        """Number of agents: the group counts (caps, for Poisson groups) plus the standing."""
        return sum(g.count for g in self.groups) + len(self.standing)

    def queue(self, name: str) -> Queue:
        """The queue called ``name`` (KeyError if none)."""
        for q in self.queues:
            if q.name == name:
                return q
        raise KeyError(name)

    def waiting_set(self, name: str) -> WaitingSet:
        """The waiting set called ``name`` (KeyError if none)."""
        for w in self.waiting_sets:
            if w.name == name:
                return w
        raise KeyError(name)

    def points(self) -> list[tuple[str, Point]]:
        """Every point of the scene with its field path: ``[(field, (x, y)), ...]`` [m]."""
        out: list[tuple[str, Point]] = []
        for q in self.queues:
            out += [(f"{q.field}.positions[{k}]", p) for k, p in enumerate(q.positions)]
        for w in self.waiting_sets:
            out += [(f"{w.field}.positions[{k}]", p) for k, p in enumerate(w.positions)]
        out += [(f"standing[{k}]", p) for k, p in enumerate(self.standing)]
        for g in self.groups:
            out.append((f"{g.field}.spawn", g.spawn))
            for s in g.journey.steps:
                if isinstance(s, WaypointStep):
                    out.append((s.field, s.point))
                elif isinstance(s, PassageStep):
                    out += [(f"{s.field} (offset -1)", s.point(-1.0)),
                            (f"{s.field} (offset +1)", s.point(1.0))]
        return out

    def passages(self) -> list[PassageStep]:
        """Every passage step of the scene's journeys."""
        return [s for g in self.groups for s in g.journey.steps if isinstance(s, PassageStep)]

    def check_walkable(self, walkable, *, note: str = "") -> None:
        """Raise :class:`ConfigError` naming the file, field and point of the first point that
        is not strictly inside ``walkable`` (a shapely geometry or anything with ``.walkable``).
        ``note`` is appended to "the walkable area" in the message.
        """
        geom = _walkable_geometry(walkable)
        import shapely

        shapely.prepare(geom)
        for fld, (x, y) in self.points():
            if not geom.contains(shapely.Point(x, y)):
                raise ConfigError(
                    f"{self.source or self.name}: {fld}: point ({x:.3f}, {y:.3f}) m is outside "
                    f"the walkable area{note} (inside a wall, furniture or off the map)"
                )
        for s in self.passages():
            (x0, y0), (x1, y1) = s.point(-1.0), s.point(1.0)
            if not geom.contains(shapely.LineString([(x0, y0), (x1, y1)])):
                raise ConfigError(
                    f"{self.source or self.name}: {s.field}: the passage's usable part "
                    f"({x0:.3f}, {y0:.3f}) -> ({x1:.3f}, {y1:.3f}) m crosses a wall or furniture"
                    f"{note}"
                )

    def to_dict(self) -> dict[str, Any]:
        """The resolved scene (place names replaced by coordinates) as a JSON-able dict."""

        def step(s: Step) -> dict[str, Any]:
            if isinstance(s, WaypointStep):
                return {"waypoint": list(s.point), "distance_m": s.distance_m}
            if isinstance(s, PassageStep):
                return {"passage": [list(s.a), list(s.b)], "distance_m": s.distance_m,
                        "margin_m": s.margin_m}
            if isinstance(s, QueueStep):
                return {"queue": s.queue}
            return {"wait": s.waiting_set, **({} if s.wait_s is None else {"wait_s": s.wait_s})}

        return {
            "name": self.name,
            "source": self.source,
            "sha256": self.sha256,
            "description": self.description,
            "dt_s": self.dt_s,
            "warmup_s": self.warmup_s,
            "model": self.model.to_dict(),
            "queues": {
                q.name: {"positions": [list(p) for p in q.positions],
                         "service_time_s": q.service_time_s}
                for q in self.queues
            },
            "waiting_sets": {
                w.name: {"positions": [list(p) for p in w.positions], "wait_s": w.wait_s}
                for w in self.waiting_sets
            },
            "standing": [list(p) for p in self.standing],
            "groups": [
                {
                    "name": g.name,
                    "count": g.count,
                    "speed": {"mean": g.speed.mean, "std": g.speed.std},
                    "radius_m": g.radius_m,
                    "time_gap_s": g.time_gap_s,
                    "start_s": g.start_s,
                    "interval_s": g.interval_s,
                    "spawn": list(g.spawn),
                    "spawn_jitter_m": g.spawn_jitter_m,
                    "arrival_rate_per_min": g.arrival_rate_per_min,
                    "party_size": list(g.party_size),
                    "lateral_spread": g.lateral_spread,
                    "lateral_drift": g.lateral_drift,
                    "spawn_along_journey": g.spawn_along_journey,
                    "journey": {"kind": g.journey.kind,
                                "steps": [step(s) for s in g.journey.steps]},
                }
                for g in self.groups
            ],
        }


MODEL_KEYS = {
    "collision_free_speed": ("kind", "strength_neighbor_repulsion", "range_neighbor_repulsion",
                             "strength_geometry_repulsion", "range_geometry_repulsion"),
    "social_force": ("kind", "body_force", "friction", "mass_kg", "reaction_time_s",
                     "agent_scale", "obstacle_scale", "force_distance_m"),
}
"""The ``model`` keys each model kind accepts."""
_TOP_KEYS = ("description", "dt_s", "warmup_s", "model", "queues", "waiting_sets", "standing",
             "groups")
_GROUP_KEYS = (
    "name", "count", "journey", "speed", "radius_m", "time_gap_s", "start_s", "interval_s",
    "spawn", "spawn_jitter_m", "arrival_rate_per_min", "party_size", "lateral_spread",
    "lateral_drift", "spawn_along_journey",
)


# ---------------------------------------------------------------------- loading
def load_scene(
    path: str | os.PathLike,
    *,
    places: Mapping[str, Any] | None = None,
    geometry=None,
) -> Scene:
    """Load and validate a scene file.

    Parameters
    ----------
    path
        A scene YAML file.
    places
        Place name → place (anything with ``.x`` and ``.y`` [m], or an ``(x, y)`` pair), used to
        resolve point names. Default: the site's ``places.yaml`` when the file lies in
        ``<site>/scenes/``.
    geometry
        The walkable area to check every point against: a shapely (Multi)Polygon or an object
        with ``.walkable`` (:class:`egomod.maps.SiteGeometry`). Default: the site's geometry
        when the file lies in ``<site>/scenes/`` and the site has a ``site.yaml``; with neither,
        the check is left to :func:`egomod.sim.crowd.simulate`.

    Raises
    ------
    ConfigError
        Unreadable YAML, an unknown or missing key, a bad value, an unknown place, a point
        outside the walkable area, a scene with no agents. The message starts with the file
        and the field path.
    """
    path = Path(path)
    try:
        raw = path.read_bytes()
    except OSError as e:
        raise ConfigError(f"{path}: cannot read scene file ({e.strerror})") from e
    try:
        data = safe_load_unique(raw.decode("utf-8"))
    except (yaml.YAMLError, UnicodeDecodeError) as e:
        raise ConfigError(f"{path}: not valid YAML: {one_line(e)}") from e
    site = _site_dir_of(path)
    if places is None and site is not None and (site / "places.yaml").is_file():
        places = _load_site_places(site / "places.yaml")
    if geometry is None and site is not None and (site / "site.yaml").is_file():
        geometry = _load_site_geometry(site)
    return parse_scene(
        data,
        name=path.stem,
        source=str(path),
        places=places,
        geometry=geometry,
        sha256=hashlib.sha256(raw).hexdigest(),
    )


def parse_scene(
    data: Any,
    *,
    name: str = "scene",
    source: str | None = None,
    places: Mapping[str, Any] | None = None,
    geometry=None,
    sha256: str | None = None,
) -> Scene:
    """Validate a scene given as a mapping (the parsed YAML) and build the :class:`Scene`.

    ``source`` names the origin in error messages (default ``name``); ``places`` and
    ``geometry`` are as in :func:`load_scene` but never looked up automatically.
    """
    r = FieldReader(source or name, places)
    top = r.mapping(data, "", allowed=_TOP_KEYS, required=("groups",))
    model = ModelParams()
    if "model" in top:
        model = parse_model(r, top["model"])
    dt_s = r.number(top.get("dt_s", 0.01), "dt_s", minimum=1e-4, exclusive=False)
    if dt_s > 0.1:
        raise r.error("dt_s", f"{dt_s} s is too coarse for the pedestrian model (use <= 0.1 s)")
    warmup_s = r.number(top.get("warmup_s", 60.0), "warmup_s", minimum=0.0)
    description = top.get("description", "")
    if not isinstance(description, str):
        raise r.error("description", f"must be text, got {description!r}")

    queues, waiting_sets = _parse_stations(r, top.get("queues", {}), top.get("waiting_sets", {}))
    standing: tuple[Point, ...] = ()
    if top.get("standing") not in (None, []):
        standing = r.points(top["standing"], "standing")

    groups_raw = top["groups"]
    if not isinstance(groups_raw, list) or not groups_raw:
        raise r.error("groups", "a scene needs a non-empty list of agent groups (no agents)")
    groups = []
    seen: set[str] = set()
    for gi, g in enumerate(groups_raw):
        groups.append(_parse_group(r, g, f"groups[{gi}]", queues, waiting_sets))
        if groups[-1].name in seen:
            raise r.error(f"groups[{gi}].name", f"duplicate group name {groups[-1].name!r}")
        seen.add(groups[-1].name)

    scene = Scene(
        name=name,
        groups=tuple(groups),
        queues=queues,
        waiting_sets=waiting_sets,
        standing=standing,
        model=model,
        dt_s=dt_s,
        warmup_s=warmup_s,
        description=description,
        source=source,
        sha256=sha256,
    )
    if geometry is not None:
        scene.check_walkable(geometry)
    return scene


def parse_model(r: FieldReader, m: Any, f: str = "model") -> ModelParams:
    """The ``model`` section: ``kind`` (default ``collision_free_speed``) and its parameters."""
    if not isinstance(m, dict):
        raise r.error(f, f"must be a mapping, got {type(m).__name__} {m!r}")
    kind = m.get("kind", "collision_free_speed")
    if kind not in MODEL_KINDS:
        raise r.error(f"{f}.kind", f"unknown model {kind!r}; expected one of {MODEL_KINDS}")
    r.mapping(m, f, allowed=MODEL_KEYS[kind])
    positive = {"mass_kg", "reaction_time_s"}
    return ModelParams(kind=kind, **{
        k: r.number(m[k], f"{f}.{k}", minimum=0.0, exclusive=k in positive)
        for k in MODEL_KEYS[kind][1:] if k in m
    })


def parse_stations(queues: Any, waiting_sets: Any, *, source: str,
                   places: Mapping[str, Any] | None = None, geometry=None
                   ) -> tuple[tuple[Queue, ...], tuple[WaitingSet, ...]]:
    """Validate the ``queues`` and ``waiting_sets`` sections of a scene on their own.

    Flow templates (:mod:`egomod.sim.families`) hold these sections for the scenes they
    generate; the same rules and messages apply. With ``geometry``, every position must lie
    strictly inside the walkable area.
    """
    r = FieldReader(source, places)
    qs, ws = _parse_stations(r, queues, waiting_sets)
    if geometry is not None:
        import shapely

        geom = _walkable_geometry(geometry)
        for st in (*qs, *ws):
            for k, (x, y) in enumerate(st.positions):
                if not geom.contains(shapely.Point(x, y)):
                    raise r.error(f"{st.field}.positions[{k}]", f"point ({x:.3f}, {y:.3f}) m "
                                                              f"is outside the walkable area")
    return qs, ws


def _parse_stations(r: FieldReader, queues_raw, waiting_raw):
    queues = tuple(
        Queue(
            name=qn,
            positions=r.points(q["positions"], f"queues.{qn}.positions"),
            service_time_s=r.number(q["service_time_s"], f"queues.{qn}.service_time_s",
                                    minimum=0.0, exclusive=True),
            field=f"queues.{qn}",
        )
        for qn, q in (
            (qn, r.mapping(q, f"queues.{qn}", allowed=("positions", "service_time_s"),
                           required=("positions", "service_time_s")))
            for qn, q in r.named(queues_raw, "queues").items()
        )
    )
    waiting_sets = tuple(
        _parse_waiting_set(r, wn, w) for wn, w in r.named(waiting_raw, "waiting_sets").items()
    )
    overlap = {q.name for q in queues} & {w.name for w in waiting_sets}
    if overlap:
        raise r.error("waiting_sets", f"names {sorted(overlap)} are also queue names")
    return queues, waiting_sets


def _parse_group(r: FieldReader, g: Any, f: str, queues, waiting_sets) -> Group:
    g = r.mapping(g, f, allowed=_GROUP_KEYS, required=("name", "count", "journey", "speed"))
    name = g["name"]
    if not isinstance(name, str) or not name:
        raise r.error(f"{f}.name", f"must be a non-empty string, got {name!r}")
    count = g["count"]
    if isinstance(count, bool) or not isinstance(count, int):
        raise r.error(f"{f}.count", f"must be an integer, got {count!r}")
    if count < 1:
        raise r.error(f"{f}.count", f"must be >= 1, got {count} (a group with no agents)")
    journey = _parse_journey(r, g["journey"], f"{f}.journey", queues, waiting_sets)
    speed = _parse_speed(r, g["speed"], f"{f}.speed")
    if "spawn" in g:
        spawn = r.point(g["spawn"], f"{f}.spawn")
    else:
        spawn = _first_point(journey.steps[0], queues, waiting_sets)
    rate = None
    if g.get("arrival_rate_per_min") is not None:
        rate = r.number(g["arrival_rate_per_min"], f"{f}.arrival_rate_per_min", minimum=0.0,
                        exclusive=True)
        if journey.kind != "path":
            raise r.error(f"{f}.arrival_rate_per_min",
                          f"Poisson arrivals need a 'path' journey (agents that leave), not "
                          f"{journey.kind!r}")
    party = r.int_range(g.get("party_size", 1), f"{f}.party_size", minimum=1)
    along = g.get("spawn_along_journey", False)
    if not isinstance(along, bool):
        raise r.error(f"{f}.spawn_along_journey", f"must be true or false, got {along!r}")
    if along and (journey.kind == "path"
                  or not any(isinstance(s, PassageStep) for s in journey.steps)
                  or any(isinstance(s, (QueueStep, WaitStep)) for s in journey.steps)):
        raise r.error(f"{f}.spawn_along_journey", "only for loop and back_and_forth journeys "
                                                  "through passages (no queues or waits)")
    if party[1] > count:
        raise r.error(f"{f}.party_size", f"parties of up to {party[1]} do not fit a group of "
                                         f"count {count}")
    return Group(
        name=name,
        count=count,
        journey=journey,
        speed=speed,
        radius_m=r.number(g.get("radius_m", 0.2), f"{f}.radius_m", minimum=0.05, exclusive=False),
        time_gap_s=r.number(g.get("time_gap_s", 1.0), f"{f}.time_gap_s", minimum=0.0,
                            exclusive=True),
        start_s=r.number(g.get("start_s", 0.0), f"{f}.start_s", minimum=0.0),
        interval_s=r.number(g.get("interval_s", 2.0), f"{f}.interval_s", minimum=0.0),
        spawn=spawn,
        spawn_jitter_m=r.number(g.get("spawn_jitter_m", 0.5), f"{f}.spawn_jitter_m",
                                minimum=0.0),
        arrival_rate_per_min=rate,
        party_size=party,
        lateral_spread=r.number(g.get("lateral_spread", DEFAULT_LATERAL_SPREAD),
                                f"{f}.lateral_spread", minimum=0.0, maximum=1.0),
        lateral_drift=r.number(g.get("lateral_drift", DEFAULT_LATERAL_DRIFT),
                               f"{f}.lateral_drift", minimum=0.0),
        spawn_along_journey=along,
        field=f,
    )


def _parse_waiting_set(r: FieldReader, wn: str, w: Any) -> WaitingSet:
    """A waiting set from explicit ``positions`` or from a ring ``around`` a point (a party
    standing together to chat)."""
    f = f"waiting_sets.{wn}"
    w = r.mapping(w, f, allowed=("positions", "wait_s", "around", "count", "radius_m"),
                  required=("wait_s",))
    wait_s = r.number(w["wait_s"], f"{f}.wait_s", minimum=0.0, exclusive=True)
    if ("positions" in w) == ("around" in w):
        raise r.error(f, "give exactly one of 'positions' (a list of points) or 'around' (a "
                         "centre point, with 'count' and 'radius_m')")
    if "positions" in w:
        extra = sorted(set(w) & {"count", "radius_m"})
        if extra:
            raise r.error(f"{f}.{extra[0]}", "only with 'around'")
        positions = r.points(w["positions"], f"{f}.positions")
    else:
        cx, cy = r.point(w["around"], f"{f}.around")
        n = r.integer(w.get("count", 3), f"{f}.count", minimum=1)
        rad = r.number(w.get("radius_m", 0.6), f"{f}.radius_m", minimum=0.0, exclusive=True)
        if n > 1 and 2 * rad * math.sin(math.pi / n) < 0.45:
            raise r.error(f"{f}.radius_m", f"{n} people on a ring of radius {rad} m stand "
                                           f"closer than 0.45 m; use a larger radius_m")
        positions = tuple((cx + rad * math.cos(2 * math.pi * k / n),
                           cy + rad * math.sin(2 * math.pi * k / n)) for k in range(n))
    return WaitingSet(name=wn, positions=positions, wait_s=wait_s, field=f)


def _parse_speed(r: FieldReader, s: Any, f: str) -> Speed:
    if isinstance(s, (int, float)) and not isinstance(s, bool):
        return Speed(mean=r.number(s, f, minimum=0.0, exclusive=True), std=0.0)
    s = r.mapping(s, f, allowed=("mean", "std"), required=("mean",))
    return Speed(
        mean=r.number(s["mean"], f"{f}.mean", minimum=0.0, exclusive=True),
        std=r.number(s.get("std", 0.0), f"{f}.std", minimum=0.0),
    )


def _parse_journey(r: FieldReader, j: Any, f: str, queues, waiting_sets) -> Journey:
    j = r.mapping(j, f, allowed=("kind", "steps"), required=("kind", "steps"))
    kind = r.choice(j["kind"], f"{f}.kind", JOURNEY_KINDS, what="journey kind")
    raw = r.steps(j["steps"], f"{f}.steps")
    qnames = {q.name for q in queues}
    wnames = {w.name for w in waiting_sets}
    steps: list[Step] = []
    for k, s in enumerate(raw):
        sf = f"{f}.steps[{k}]"
        if isinstance(s, (str, list)):
            steps.append(WaypointStep(point=r.point(s, sf), field=sf))
            continue
        if not isinstance(s, dict) or len(set(s) & {"waypoint", "passage", "queue", "wait"}) != 1:
            raise r.error(sf, f"a step is a point (place name or [x, y]) or a mapping with "
                              f"exactly one of 'waypoint', 'passage', 'queue', 'wait'; got {s!r}")
        if "passage" in s:
            steps.append(_parse_passage(r, s, sf))
        elif "waypoint" in s:
            s = r.mapping(s, sf, allowed=("waypoint", "distance_m"))
            steps.append(WaypointStep(
                point=r.point(s["waypoint"], f"{sf}.waypoint"),
                distance_m=r.number(s.get("distance_m", DEFAULT_WAYPOINT_DISTANCE_M),
                                    f"{sf}.distance_m", minimum=0.0, exclusive=True),
                field=f"{sf}.waypoint",
            ))
        elif "queue" in s:
            s = r.mapping(s, sf, allowed=("queue",))
            if s["queue"] not in qnames:
                raise r.error(f"{sf}.queue", f"no queue {s['queue']!r} in 'queues' "
                                             f"(defined: {sorted(qnames)})")
            steps.append(QueueStep(queue=s["queue"], field=f"{sf}.queue"))
        else:
            s = r.mapping(s, sf, allowed=("wait", "wait_s"))
            if s["wait"] not in wnames:
                raise r.error(f"{sf}.wait", f"no waiting set {s['wait']!r} in 'waiting_sets' "
                                            f"(defined: {sorted(wnames)})")
            wait_s = None
            if "wait_s" in s:
                wait_s = r.number(s["wait_s"], f"{sf}.wait_s", minimum=0.0, exclusive=True)
            steps.append(WaitStep(waiting_set=s["wait"], wait_s=wait_s, field=f"{sf}.wait"))
    # JuPedSim gives a stage one transition per journey, so a shared queue or waiting set can
    # appear once per journey period (back_and_forth walks the inner steps twice).
    period = steps + list(reversed(steps[1:-1])) if kind == "back_and_forth" else steps
    used: dict[str, str] = {}
    for s in period:
        key = s.queue if isinstance(s, QueueStep) else (
            s.waiting_set if isinstance(s, WaitStep) else None)
        if key is None:
            continue
        if key in used:
            hint = (" (back_and_forth walks the inner steps twice: put queues and waits at its "
                    "ends)" if kind == "back_and_forth" else "")
            raise r.error(s.field, f"{key!r} appears twice in one journey{hint}; JuPedSim "
                                   f"allows one transition per stage and journey")
        used[key] = s.field
    if kind == "path" and not isinstance(steps[-1], (WaypointStep, PassageStep)):
        raise r.error(f"{f}.steps[{len(steps) - 1}]", "a 'path' journey must end at a waypoint "
                                                       "or a passage (where its agents leave "
                                                       "the scene)")
    return Journey(kind=kind, steps=tuple(steps))


def _parse_passage(r: FieldReader, s: dict, sf: str) -> PassageStep:
    s = r.mapping(s, sf, allowed=("passage", "distance_m", "margin_m"))
    ends = s["passage"]
    if not isinstance(ends, list) or len(ends) != 2:
        raise r.error(f"{sf}.passage", f"a passage is two points [a, b] (a segment across a "
                                       f"corridor or door), got {ends!r}")
    a = r.point(ends[0], f"{sf}.passage[0]")
    b = r.point(ends[1], f"{sf}.passage[1]")
    step = PassageStep(
        a=a, b=b,
        distance_m=r.number(s.get("distance_m", DEFAULT_PASSAGE_DISTANCE_M),
                            f"{sf}.distance_m", minimum=0.0, exclusive=True),
        margin_m=r.number(s.get("margin_m", DEFAULT_PASSAGE_MARGIN_M), f"{sf}.margin_m",
                          minimum=0.0),
        field=f"{sf}.passage",
    )
    if step.half_width <= 0:
        raise r.error(f"{sf}.passage", f"passage {list(a)} -> {list(b)} is "
                                       f"{math.dist(a, b):.2f} m long, not longer than twice "
                                       f"margin_m = {step.margin_m} m")
    return step


def _first_point(step: Step, queues, waiting_sets) -> Point:
    if isinstance(step, WaypointStep):
        return step.point
    if isinstance(step, PassageStep):
        return step.midpoint
    if isinstance(step, QueueStep):
        return next(q for q in queues if q.name == step.queue).positions[-1]
    return next(w for w in waiting_sets if w.name == step.waiting_set).positions[0]


# ---------------------------------------------------------------------- helpers
def _walkable_geometry(geometry):
    """The shapely geometry of a walkable area given as shapely or as a SiteGeometry."""
    geom = getattr(geometry, "walkable", geometry)
    if not hasattr(geom, "geom_type") or geom.geom_type not in ("Polygon", "MultiPolygon"):
        raise ConfigError(
            f"the walkable area must be a shapely Polygon/MultiPolygon or have .walkable, got "
            f"{type(geometry).__name__}"
        )
    return geom


def _site_dir_of(path: Path) -> Path | None:
    parent = path.resolve().parent
    return parent.parent if parent.name == "scenes" else None


def _load_site_places(path: Path) -> Mapping[str, Any]:
    from egomod.maps import load_places  # site maps are optional for plain [x, y] scenes

    return load_places(path)


def _load_site_geometry(site: Path):
    from egomod.maps import SiteGeometry

    return SiteGeometry.load(site)


def list_scenes(site: str | os.PathLike) -> list[Path]:
    """The scene files of a site (name or folder), sorted: ``<site>/scenes/*.yaml``."""
    from egomod.paths import resolve_site

    return sorted((resolve_site(site) / "scenes").glob("*.yaml"))
