"""Scene families: many scenes drawn from a site's *flow template* (``maps/<site>/flows.yaml``).

A model can only learn to read a clip if, across its training scenes, what the robot sees in a
2 s clip tells something about the flows it cannot see. Hand-made scenes are too few and too
alike for that. A flow template describes the site's **circulation structure** — named loops,
two-way corridors, one-way paths and origin–destination errands over its passages and places —
and :func:`generate_family` draws scenes from it: each scene switches a few elements on (at
least one loop when the template has loops; elements drawn with odds in proportion to their
``frequency``), walks every loop in a random sense and every path in a random direction, and
gives each element a random share of a random number of people (a head count for loops and
corridors, a Poisson arrival rate for paths and errands). Structure is what makes a local view
predictive: a loop spans several corridors, so seeing one of them tells the sense of the rest.

Guarantees (tested): the same template, ``count`` and ``seed`` give byte-identical files;
every loop and every path occurs in both senses in a family of two scenes or more (the senses
of each are balanced: as many forward as reverse, ± 1); no two scenes are equal; every scene is
a valid scene file (:func:`egomod.sim.scene.parse_scene`, walkable area checked).

The template schema is in ``docs/simulation.md``; in short::

    people: [6, 30]                        # people per scene (walking + standing)
    warmup_s: 60
    speed: [1.0, 1.35]                     # range of a group's mean desired speed [m/s]
    passages: {central_s: [[11.5, 14.8], [14.5, 14.8]], ...}
    queues: {...}                          # as in a scene; used by errands
    waiting_sets: {...}
    chat_spots: {lobby: {at: [9, 12], radius_m: 0.5}}
    elements_per_scene: [2, 4]             # how many elements a scene switches on
    elements:
      west_circuit: {kind: loop, via: [central_s, central_n, west_n, west_s], frequency: 2}
      central:      {kind: corridor, via: [central_s, central_n], people: [2, 12]}
      staff:        {kind: path, via: [entrance, central_s, day_room]}
      admissions:   {kind: errand, via: [entrance, {queue: reception}, {wait: waiting}, exit]}
"""

from __future__ import annotations

import hashlib
import json
import math
import os
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
import yaml

from egomod.config import load_yaml_mapping
from egomod.errors import ConfigError
from egomod.sim.yaml_reader import FieldReader, Point

TEMPLATE_FILE = "flows.yaml"
"""The flow template of a site: ``maps/<site>/flows.yaml``."""

FAMILY_FILE = "family.json"
"""Written next to a family's scene files: generator settings and one summary per scene."""

ELEMENT_KINDS = ("loop", "corridor", "path", "errand")
"""``loop``: a closed circuit walked in one sense (random per scene) by a constant head count.
``corridor``: two-way traffic between the ends of ``via`` (back and forth, both directions at
once: counter-flow, lanes form from the pedestrian model). ``path``: a one-way route walked in a
random direction by Poisson arrivals who leave at its end. ``errand``: an origin–destination
demand in the order given (queues and waits allowed), Poisson arrivals."""

MAX_DENSITY = 0.7
"""Most people per square metre of an element's route (length × narrowest passage) a template
may ask for [1/m²]; denser crowds jam in the collision-free speed model."""

PEOPLE_PER_ELEMENT = 10
"""A scene of N people switches on at most ``N // 10`` elements (and at least the template's
minimum): thin flows of one or two people per element look like nothing a building has."""

_LINE_OF_SIGHT_CLEARANCE = 0.15  # [m]: a template leg must keep this far from walls


# ---------------------------------------------------------------------- the template
@dataclass(frozen=True)
class Element:
    """One circulation element of a flow template.

    Attributes
    ----------
    name, kind : str
        ``kind`` is one of :data:`ELEMENT_KINDS`.
    via : tuple
        Resolved scene steps in the template's order ("forward"): ``{"passage": [a, b]}``,
        ``[x, y]``, ``{"queue": name}`` or ``{"wait": name}``.
    centres : tuple of (x, y) or None
        The point each step stands for [m] (a passage's midpoint), None for queues and waits.
    frequency : float
        Relative odds of the element being among a scene's elements.
    people : (int, int)
        Bounds of its people (head count, or the cap of a Poisson element).
    weight : float
        Its relative share of a scene's people.
    party_size : (int, int)
    counter_share : (float, float)
        Loops and paths: range of the share of their people who walk the other way (real
        circulation is rarely strictly one-way); drawn per scene. Default ``(0.15, 0.4)``.
    route_m : float
        Length of the centre line through ``via`` [m] (closed for loops).
    width_m : float
        Narrowest passage on the route [m] (1.2 m where there is none).
    """

    name: str
    kind: str
    via: tuple
    centres: tuple
    frequency: float
    people: tuple[int, int]
    weight: float
    party_size: tuple[int, int]
    counter_share: tuple[float, float]
    route_m: float
    width_m: float
    field: str = ""

    @property
    def directed(self) -> bool:
        """Loops and paths have a sense drawn per scene; corridors and errands do not."""
        return self.kind in ("loop", "path")


@dataclass(frozen=True)
class FlowTemplate:
    """A site's circulation structure, loaded from its ``flows.yaml``.

    Attributes
    ----------
    site : str
        The site folder's name.
    site_dir : str
        The site folder.
    source, sha256 : str
        The template file and the SHA-256 of its bytes.
    people : (int, int)
        People per scene, walking and standing.
    warmup_s : float
    speed : (float, float)
        Range of a group's mean desired speed [m/s].
    speed_std : float
        Standard deviation of the desired speed within a group [m/s].
    model : dict
        The scenes' ``model`` section.
    queues, waiting_sets : dict
        Scene-schema definitions (raw), copied into the scenes that use them.
    wait_s : dict
        Waiting set name → its ``wait_s`` [s].
    chat_spots : dict
        Name → ``((x, y), radius_m)``: where 2–3 people may stand and talk.
    standing_probability : float
        Chance that a scene has people standing at a given chat spot.
    elements_per_scene : (int, int)
        Range of the number of elements a scene switches on.
    elements : tuple of Element
    description : str
    """

    site: str
    site_dir: str
    source: str
    sha256: str
    people: tuple[int, int]
    warmup_s: float
    speed: tuple[float, float]
    speed_std: float
    model: dict
    queues: dict
    waiting_sets: dict
    wait_s: dict
    chat_spots: dict
    standing_probability: float
    elements_per_scene: tuple[int, int]
    elements: tuple[Element, ...]
    description: str = ""

    def element(self, name: str) -> Element:
        for e in self.elements:
            if e.name == name:
                return e
        raise KeyError(name)


_TOP_KEYS = ("description", "people", "warmup_s", "speed", "speed_std", "model", "passages",
             "queues", "waiting_sets", "chat_spots", "standing_probability",
             "elements_per_scene", "elements")
_ELEMENT_KEYS = ("kind", "via", "frequency", "people", "weight", "party_size",
                 "counter_share", "description")


def load_flow_template(site: str | os.PathLike, path: str | os.PathLike | None = None
                       ) -> FlowTemplate:
    """Load and validate the flow template of ``site`` (default ``<site>/flows.yaml``).

    Raises
    ------
    ConfigError
        One line naming the file and the field: an unknown key, an unknown place, passage,
        queue or waiting set, a passage or leg of a route that crosses a wall, a density
        that does not fit its route, a bad range.
    """
    from egomod.maps import Site

    site_obj = Site.load(site)
    path = Path(path) if path is not None else site_obj.directory / TEMPLATE_FILE
    if not path.is_file():
        raise ConfigError(f"{path}: no flow template (site {site_obj.name!r} has no "
                          f"{TEMPLATE_FILE}; write one, see docs/simulation.md)")
    raw = path.read_bytes()
    data = load_yaml_mapping(path, what="flow template")
    return parse_flow_template(data, site=site_obj, source=str(path),
                               sha256=hashlib.sha256(raw).hexdigest())


def parse_flow_template(data: Any, *, site, source: str, sha256: str = "") -> FlowTemplate:
    """Validate a flow template given as a mapping; ``site`` is an :class:`egomod.maps.Site`."""
    import shapely

    r = FieldReader(source, site.places)
    top = r.mapping(data, "", allowed=_TOP_KEYS, required=("people", "elements"))
    walk = site.geometry.walkable
    area_m2 = float(walk.area)
    people = r.int_range(top["people"], "people", minimum=1)
    if people[1] > 0.3 * area_m2:
        raise r.error("people", f"up to {people[1]} people do not fit the site's "
                                f"{area_m2:.0f} m² walkable area (at most 0.3 per m²)")
    speed = r.num_range(top.get("speed", [1.0, 1.35]), "speed", minimum=0.2)
    speed_std = r.number(top.get("speed_std", 0.15), "speed_std", minimum=0.0)
    warmup_s = r.number(top.get("warmup_s", 60.0), "warmup_s", minimum=0.0)
    from egomod.sim.scene import parse_model

    model = dict(top.get("model", {}))
    parse_model(r, model)  # the scenes' model section: checked here, copied as written
    clear = walk.buffer(-_LINE_OF_SIGHT_CLEARANCE)
    shapely.prepare(clear)

    passages: dict[str, tuple[Point, Point]] = {}
    for name, seg in r.named(top.get("passages", {}), "passages").items():
        f = f"passages.{name}"
        if name in site.places:
            raise r.error(f, f"{name!r} is also a place name; passage names must differ")
        if not isinstance(seg, list) or len(seg) != 2:
            raise r.error(f, f"a passage is two points [a, b], got {seg!r}")
        passages[name] = (r.point(seg[0], f"{f}[0]"), r.point(seg[1], f"{f}[1]"))
    queues = r.named(top.get("queues", {}), "queues")
    waiting_sets = r.named(top.get("waiting_sets", {}), "waiting_sets")
    # The generated scenes copy these sections: they must be valid scene sections here.
    from egomod.sim.scene import parse_stations

    parsed_qs, parsed_ws = parse_stations(queues, waiting_sets, source=source,
                                          places=site.places, geometry=walk)
    wait_s = {w.name: w.wait_s for w in parsed_ws}
    stations = {st.name: st.positions for st in (*parsed_qs, *parsed_ws)}
    # Scenes get the sections with coordinates, so that a scene file stands on its own.
    queues = {q.name: {"positions": [list(p) for p in q.positions],
                       "service_time_s": q.service_time_s} for q in parsed_qs}
    waiting_sets = {w.name: {"positions": [[round(x, 6), round(y, 6)] for x, y in w.positions],
                             "wait_s": w.wait_s} for w in parsed_ws}

    chat_spots = {}
    for name, c in r.named(top.get("chat_spots", {}), "chat_spots").items():
        f = f"chat_spots.{name}"
        c = r.mapping(c, f, allowed=("at", "radius_m"), required=("at",))
        at = r.point(c["at"], f"{f}.at")
        rad = r.number(c.get("radius_m", 0.45), f"{f}.radius_m", minimum=0.25)
        ring = shapely.Point(at).buffer(rad + 0.25)
        if not walk.contains(ring):
            raise r.error(f, f"a chat spot at {list(at)} with radius {rad} m does not fit the "
                             f"walkable area (walls or furniture within {rad + 0.25:.2f} m)")
        chat_spots[name] = (at, rad)
    standing_p = r.number(top.get("standing_probability", 0.5), "standing_probability",
                          minimum=0.0, maximum=1.0)

    elements = []
    for name, e in r.named(top["elements"], "elements").items():
        elements.append(_parse_element(r, name, e, passages, stations, clear, walk, people))
    if not elements:
        raise r.error("elements", "a flow template needs at least one element")
    per_scene = r.int_range(top.get("elements_per_scene", [2, 4]), "elements_per_scene",
                            minimum=1)
    if per_scene[1] > len(elements):
        raise r.error("elements_per_scene", f"up to {per_scene[1]} elements per scene, but the "
                                            f"template has {len(elements)}")
    return FlowTemplate(
        site=site.name, site_dir=str(site.directory), source=source, sha256=sha256,
        people=people, warmup_s=warmup_s,
        speed=speed, speed_std=speed_std, model=dict(model), queues=dict(queues),
        waiting_sets=dict(waiting_sets), wait_s=wait_s, chat_spots=chat_spots,
        standing_probability=standing_p, elements_per_scene=per_scene,
        elements=tuple(elements),
        description=str(top.get("description", "")),
    )


def _parse_element(r: FieldReader, name: str, e: Any, passages, stations, clear, walk,
                   site_people) -> Element:
    import shapely

    f = f"elements.{name}"
    e = r.mapping(e, f, allowed=_ELEMENT_KEYS, required=("kind", "via"))
    kind = r.choice(e["kind"], f"{f}.kind", ELEMENT_KINDS, what="element kind")
    raw = r.steps(e["via"], f"{f}.via")
    via, centres, widths, stops = [], [], [], []  # stops: (k, first position, size)
    for k, s in enumerate(raw):
        sf = f"{f}.via[{k}]"
        if isinstance(s, str) and s in passages:
            a, b = passages[s]
            via.append({"passage": [list(a), list(b)]})
            centres.append(((a[0] + b[0]) / 2, (a[1] + b[1]) / 2))
            widths.append(math.dist(a, b))
            # The crossing points of agents (0.3 m from the ends) must be walkable.
            length = math.dist(a, b)
            if length <= 0.6:
                raise r.error(sf, f"passage {s!r} is {length:.2f} m long: too short to cross")
            w = (length / 2 - 0.3) / length
            m = centres[-1]
            p0 = (m[0] - w * (b[0] - a[0]), m[1] - w * (b[1] - a[1]))
            p1 = (m[0] + w * (b[0] - a[0]), m[1] + w * (b[1] - a[1]))
            if not walk.contains(shapely.LineString([p0, p1])):
                raise r.error(sf, f"passage {s!r} ({list(a)} -> {list(b)}) crosses a wall or "
                                  f"furniture")
        elif isinstance(s, dict) and set(s) == {"queue"}:
            if kind != "errand":
                raise r.error(sf, "queues belong in 'errand' elements")
            if s["queue"] not in stations:
                raise r.error(sf, f"no queue {s['queue']!r} in 'queues' (defined: "
                                  f"{sorted(stations)})")
            via.append({"queue": s["queue"]})
            centres.append(None)
            stops.append((k, stations[s["queue"]][0], len(stations[s["queue"]])))
        elif isinstance(s, dict) and set(s) <= {"wait", "wait_s"} and "wait" in s:
            if kind != "errand":
                raise r.error(sf, "waits belong in 'errand' elements")
            if s["wait"] not in stations:
                raise r.error(sf, f"no waiting set {s['wait']!r} in 'waiting_sets' (defined: "
                                  f"{sorted(stations)})")
            if "wait_s" in s:
                r.number(s["wait_s"], f"{sf}.wait_s", minimum=0.0, exclusive=True)
            via.append(dict(s))
            centres.append(None)
            stops.append((k, stations[s["wait"]][0], len(stations[s["wait"]])))
        elif isinstance(s, str) and s not in r.places:
            raise r.error(sf, f"unknown passage or place {s!r} (passages: "
                              f"{', '.join(sorted(passages)) or 'none'}; places: "
                              f"{', '.join(sorted(r.places))})")
        else:
            p = r.point(s, sf)
            if not clear.contains(shapely.Point(p)):
                raise r.error(sf, f"point {list(p)} is not in the walkable area (or within "
                                  f"{_LINE_OF_SIGHT_CLEARANCE} m of a wall)")
            via.append(list(p))
            centres.append(p)
    if kind in ("loop", "corridor") and not any("passage" in v for v in via if
                                                isinstance(v, dict)):
        raise r.error(f"{f}.via", f"a {kind} needs at least one passage (a segment across a "
                                  f"corridor or door), so that its stream has a width")
    # "A loop through a wall": every straight leg between consecutive points must be walkable.
    closed = kind == "loop"
    n = len(centres)
    route = 0.0
    near = list(centres)
    for k, p, _ in stops:
        near[k] = p  # the route's length counts the walk to a queue's head or a first seat
    for k in range(n if closed else n - 1):
        a, b = centres[k], centres[(k + 1) % n]
        route += math.dist(near[k], near[(k + 1) % n])
        if a is None or b is None:
            continue  # JuPedSim routes to queues and seats on its own
        if not clear.contains(shapely.LineString([a, b])):
            raise r.error(f"{f}.via[{k}] -> via[{(k + 1) % n}]",
                          f"the straight leg ({a[0]:.2f}, {a[1]:.2f}) -> ({b[0]:.2f}, "
                          f"{b[1]:.2f}) m crosses a wall or furniture; add a passage or point "
                          f"where the route turns")
    width = min(widths) if widths else 1.2
    default_people = [1 if kind != "corridor" else 2, site_people[1]]
    people = r.int_range(e.get("people", default_people), f"{f}.people",
                         minimum=1 if kind != "corridor" else 2)
    capacity = int(route * width * MAX_DENSITY) + sum(size for _, _, size in stops)
    if people[1] > max(capacity, 2):
        raise r.error(f"{f}.people", f"up to {people[1]} people do not fit this {kind}: its "
                                     f"route of {route:.1f} m by {width:.1f} m holds about "
                                     f"{max(capacity, 2)} at {MAX_DENSITY} per m²")
    party = r.int_range(e.get("party_size", 1), f"{f}.party_size", minimum=1)
    if "counter_share" in e and kind not in ("loop", "path"):
        raise r.error(f"{f}.counter_share", f"only loops and paths have a sense to walk "
                                            f"against, not a {kind}")
    counter = r.num_range(e.get("counter_share", [0.25, 0.45]), f"{f}.counter_share")
    if counter[1] >= 0.5:
        raise r.error(f"{f}.counter_share", f"must stay below 0.5 (else the 'other way' is the "
                                            f"main sense), got {list(counter)}")
    if party[1] > people[1]:
        raise r.error(f"{f}.party_size", f"parties of up to {party[1]} exceed people "
                                         f"{list(people)}")
    return Element(
        name=name, kind=kind, via=tuple(via), centres=tuple(centres),
        frequency=r.number(e.get("frequency", 1.0), f"{f}.frequency", minimum=0.0,
                           exclusive=True),
        people=people, weight=r.number(e.get("weight", 1.0), f"{f}.weight", minimum=0.0,
                                       exclusive=True),
        party_size=party, counter_share=counter, route_m=route, width_m=width, field=f,
    )


# ---------------------------------------------------------------------- generation
@dataclass(frozen=True)
class GeneratedScene:
    """One scene of a family.

    Attributes
    ----------
    name : str
        ``<site>_s<seed>_<k>`` (file stem).
    text : str
        The scene file's content (YAML with a provenance header).
    sha256 : str
        SHA-256 of ``text`` encoded as UTF-8 (what :func:`~egomod.sim.scene.load_scene`
        records for the written file).
    summary : dict
        ``people`` (walking + standing), ``standing``, ``elements``: one entry per active
        element with ``name``, ``kind``, ``sense`` (``forward``/``reverse``/None), ``people``
        and, for Poisson elements, ``rate_per_min``.
    """

    name: str
    text: str
    sha256: str
    summary: dict = field(default_factory=dict)


def generate_family(template: FlowTemplate, *, count: int, seed: int) -> list[GeneratedScene]:
    """Draw ``count`` scenes from ``template`` with ``seed`` (see the module doc)."""
    from egomod.maps import Site
    from egomod.sim.scene import parse_scene

    if isinstance(count, bool) or not isinstance(count, (int, np.integer)) or count < 1:
        raise ConfigError(f"count must be an integer >= 1, got {count!r}")
    if isinstance(seed, bool) or not isinstance(seed, (int, np.integer)) or seed < 0:
        raise ConfigError(f"seed must be a non-negative integer, got {seed!r}")
    count, seed = int(count), int(seed)
    active, senses, people = _family_plan(template, count, seed)
    site = Site.load(template.site_dir)
    scenes: list[GeneratedScene] = []
    seen: set[str] = set()
    for k in range(count):
        for attempt in range(100):
            data, summary = _draw_scene(template, k, seed, attempt, active[k], senses[k],
                                        int(people[k]))
            key = hashlib.sha256(json.dumps(data, sort_keys=True).encode()).hexdigest()
            if key not in seen:
                break
        else:  # pragma: no cover - a template whose scenes barely vary
            raise ConfigError(f"{template.source}: cannot draw {count} distinct scenes")
        seen.add(key)
        name = f"{template.site}_s{seed}_{k:04d}"
        parse_scene(data, name=name, source=f"{name}.yaml", places=site.places,
                    geometry=site.geometry)  # every generated scene is a valid scene
        text = _scene_text(template, name, k, count, seed, data)
        scenes.append(GeneratedScene(name=name, text=text,
                                     sha256=hashlib.sha256(text.encode()).hexdigest(),
                                     summary=summary))
    return scenes


def _family_plan(template: FlowTemplate, count: int, seed: int):
    """Which elements each scene switches on, and the sense of each directed one.

    A scene of ``N`` people (uniform in the template's ``people``) switches on ``m`` elements,
    ``m`` uniform in ``elements_per_scene`` but at most ``N // PEOPLE_PER_ELEMENT`` (so that
    flows are not spread a person thin), drawn without replacement with odds in proportion to
    their ``frequency``, at least one of them a loop (when the template has loops) and, when
    ``m >= 2``, one a two-way corridor (when it has corridors); the step that follows may add
    an element to a scene (see :func:`_add_occurrence`). Every
    directed element (loop, path) then occurs in at least two scenes when ``count >= 2``
    (added where a scene has room, else in place of an element that scene can spare), with as
    many forward as reverse occurrences (± 1, random order).
    """
    rng = np.random.default_rng([seed, count, 0])
    els = template.elements
    n_el = len(els)
    freq = np.array([e.frequency for e in els])
    loops = np.array([e.kind == "loop" for e in els])
    corridors = np.array([e.kind == "corridor" for e in els])
    active = np.zeros((count, n_el), dtype=bool)
    people = rng.integers(template.people[0], template.people[1] + 1, size=count)
    lo, hi = template.elements_per_scene
    for k in range(count):
        hi_k = max(lo, min(hi, int(people[k]) // PEOPLE_PER_ELEMENT))
        m = int(rng.integers(lo, hi_k + 1))
        if loops.any():
            first = int(rng.choice(np.flatnonzero(loops), p=freq[loops] / freq[loops].sum()))
            active[k, first] = True
        if m >= 2 and corridors.any():  # and two-way traffic: real corridors carry both ways
            second = int(rng.choice(np.flatnonzero(corridors),
                                    p=freq[corridors] / freq[corridors].sum()))
            active[k, second] = True
        room = np.array([e.people[1] for e in els])
        # m elements, and more (up to the range's maximum) while they cannot hold N people
        while active[k].sum() < m or (room[active[k]].sum() < people[k]
                                      and active[k].sum() < hi):
            left = np.flatnonzero(~active[k])
            active[k, int(rng.choice(left, p=freq[left] / freq[left].sum()))] = True
    senses = np.zeros((count, n_el), dtype=np.int8)  # +1 forward, -1 reverse, 0 undirected
    directed = np.array([e.directed for e in els])
    need = min(2, count)
    for j in np.flatnonzero(directed):
        while active[:, j].sum() < need:
            _add_occurrence(active, j, hi, loops, corridors, directed, need, rng)
    for j in np.flatnonzero(directed):
        where = np.flatnonzero(active[:, j])
        signs = np.array([1, -1] * (len(where) // 2 + 1), dtype=np.int8)[:len(where)]
        senses[where, j] = rng.permutation(signs)
    return active, senses, people


def _add_occurrence(active, j: int, hi: int, loops, corridors, directed, need: int,
                    rng) -> None:
    """Switch element ``j`` on in one more scene, in this order of preference: a scene with
    room for another element that already has two-way traffic; a scene where ``j`` can take
    the place of an element it does not need (not a directed element at its minimum count,
    not its only loop or only corridor); any scene with room; any scene."""
    free = np.flatnonzero(~active[:, j])
    with_room = free[active[free].sum(axis=1) < hi]
    two_way = with_room[active[with_room][:, corridors].any(axis=1)] if corridors.any() \
        else with_room
    if len(two_way):
        active[int(rng.choice(two_way)), j] = True
        return
    for k in rng.permutation(free):
        spare = [i for i in np.flatnonzero(active[k])
                 if not (directed[i] and active[:, i].sum() <= need)
                 and not (loops[i] and not loops[j] and active[k, loops].sum() == 1)
                 and not (corridors[i] and active[k, corridors].sum() == 1)]
        if spare:
            active[k, int(rng.choice(spare))] = False
            active[k, j] = True
            return
    active[int(rng.choice(with_room if len(with_room) else free)), j] = True


def _draw_scene(template: FlowTemplate, k: int, seed: int, attempt: int, active, senses,
                total: int):
    """The scene dict and summary of scene ``k`` of ``total`` people (``attempt`` > 0 only to
    redraw a duplicate)."""
    rng = np.random.default_rng([seed, k, 1 + attempt])
    els = [(e, int(s)) for e, on, s in zip(template.elements, active, senses, strict=True)
           if on]
    # Standing people first (they count towards the scene's people).
    standing: list[list[float]] = []
    for (cx, cy), rad in template.chat_spots.values():
        if rng.random() < template.standing_probability and total - len(standing) >= 4:
            n = int(rng.integers(2, 4))
            phase = float(rng.uniform(0, 2 * math.pi))
            standing += [[round(cx + rad * math.cos(phase + 2 * math.pi * i / n), 3),
                          round(cy + rad * math.sin(phase + 2 * math.pi * i / n), 3)]
                         for i in range(n)]
    walking = max(total - len(standing), len(els))
    weights = np.array([e.weight for e, _ in els]) * rng.uniform(0.5, 1.5, len(els))
    shares = _fit_shares(walking, weights, [e.people for e, _ in els])
    spread = round(float(rng.uniform(0.3, 0.7)), 3)
    drift = round(float(rng.uniform(0.05, 0.2)), 3)
    groups, used_q, used_w, summary_els = [], set(), set(), []
    for (e, sense), n in zip(els, shares, strict=True):
        speed = round(float(rng.uniform(*template.speed)), 3)
        n_counter = 0
        if e.directed and n >= 2:
            n_counter = int(round(n * float(rng.uniform(*e.counter_share))))
            if n >= 3 and e.counter_share[1] > 0:
                n_counter = max(1, n_counter)
        entry = {"name": e.name, "kind": e.kind,
                 "sense": None if not e.directed else ("forward" if sense > 0 else "reverse"),
                 "people": n}
        if e.directed:
            entry["counter"] = n_counter
        parts = [(e.name, n - n_counter, sense)]
        if n_counter:
            parts.append((f"{e.name}_counter", n_counter, -sense))
        for gname, gn, gsense in parts:
            via = list(e.via) if gsense >= 0 else list(reversed(e.via))
            g: dict[str, Any] = {
                "name": gname, "count": gn,
                "speed": {"mean": speed, "std": template.speed_std},
                "lateral_spread": spread, "lateral_drift": drift,
            }
            if e.party_size[1] > 1 and gn > 1:
                g["party_size"] = [min(e.party_size[0], gn), min(e.party_size[1], gn)]
            if e.kind in ("loop", "corridor"):
                g["spawn_along_journey"] = True
                g["journey"] = {"kind": "loop" if e.kind == "loop" else "back_and_forth",
                                "steps": via}
            else:
                trip_s = 1.2 * e.route_m / speed + sum(
                    float(v.get("wait_s", template.wait_s[v["wait"]]))
                    for v in via if isinstance(v, dict) and "wait" in v)
                rate = round(60.0 * gn / max(trip_s, 1.0) * float(rng.uniform(0.8, 1.2)), 3)
                g["arrival_rate_per_min"] = rate
                g["journey"] = {"kind": "path", "steps": via}
                entry["rate_per_min"] = round(entry.get("rate_per_min", 0.0) + rate, 3)
            groups.append(g)
        for v in e.via:
            if isinstance(v, dict) and "queue" in v:
                used_q.add(v["queue"])
            if isinstance(v, dict) and "wait" in v:
                used_w.add(v["wait"])
        summary_els.append(entry)
    data: dict[str, Any] = {"warmup_s": template.warmup_s}
    if template.model:
        data["model"] = dict(template.model)
    if used_q:
        data["queues"] = {q: template.queues[q] for q in sorted(used_q)}
    if used_w:
        data["waiting_sets"] = {w: template.waiting_sets[w] for w in sorted(used_w)}
    if standing:
        data["standing"] = standing
    data["groups"] = groups
    people = sum(g["count"] for g in groups) + len(standing)
    summary = {"people": people, "standing": len(standing), "elements": summary_els}
    data = {"description": _describe(summary), **data}
    return data, summary


def _fit_shares(total: int, weights: np.ndarray, bounds) -> list[int]:
    """``total`` split in proportion to ``weights`` within each share's ``[lo, hi]`` bounds.

    Largest-remainder rounding, then shares clipped to their bounds and what clipping took
    away (or added) handed to (taken from) the others in proportion to their weights, one at
    a time, while there is room. The sum is ``total`` unless the bounds forbid it.
    """
    lo = np.array([b[0] for b in bounds])
    hi = np.array([b[1] for b in bounds])
    raw = total * weights / weights.sum()
    out = np.floor(raw).astype(int)
    for i in np.argsort(-(raw - np.floor(raw)), kind="stable")[:total - out.sum()]:
        out[i] += 1
    out = np.clip(out, lo, hi)
    while out.sum() != total:
        grow = out.sum() < total
        free = (out < hi) if grow else (out > lo)
        if not free.any():
            break
        # the share furthest below (above) its weighted part moves by one person
        gap = (raw - out) if grow else (out - raw)
        i = int(np.argmax(np.where(free, gap, -np.inf)))
        out[i] += 1 if grow else -1
    return [int(v) for v in out]


def _describe(summary: dict) -> str:
    parts = []
    for e in summary["elements"]:
        what = f"{e['name']} ({e['kind']}"
        if e["sense"]:
            what += f", {e['sense']}"
        what += f", {e['people']}"
        if e.get("counter"):
            what += f" ({e['counter']} the other way)"
        if "rate_per_min" in e:
            what += f" max, {e['rate_per_min']:g}/min"
        parts.append(what + ")")
    if summary["standing"]:
        parts.append(f"{summary['standing']} standing")
    return f"{summary['people']} people: " + "; ".join(parts)


def _scene_text(template: FlowTemplate, name: str, k: int, count: int, seed: int,
                data: dict) -> str:
    header = (f"# {name}: scene {k} of a family of {count} drawn from the flow template of site "
              f"{template.site!r}\n# (template sha256 {template.sha256[:16]}, seed {seed}) by "
              f"`egomod scenes generate`. Generated: do not edit, regenerate.\n")
    return header + yaml.dump(data, Dumper=_SceneDumper, sort_keys=False, width=100)


class _SceneDumper(yaml.SafeDumper):
    """Block style, except lists of plain values (points, ranges), which stay on one line."""


def _represent_list(dumper: yaml.SafeDumper, data: list):
    flow = all(not isinstance(v, (list, dict))
               or (isinstance(v, list) and all(not isinstance(w, (list, dict)) for w in v))
               for v in data) and len(data) <= 2 or all(not isinstance(v, (list, dict))
                                                       for v in data)
    return dumper.represent_sequence("tag:yaml.org,2002:seq", data, flow_style=flow)


_SceneDumper.add_representer(list, _represent_list)


def write_family(scenes: list[GeneratedScene], out: str | os.PathLike, *,
                 template: FlowTemplate, count: int, seed: int) -> Path:
    """Write the scene files and :data:`FAMILY_FILE` into ``out`` (atomically, each file).

    ``out`` must be new, empty, or hold the same family (same template, count and seed),
    which is then rewritten identically.
    """
    from egomod.io import atomic_write

    out = Path(out)
    meta = {
        "format": "egomod.scene_family", "version": 1, "site": template.site,
        "template": Path(template.source).name, "template_sha256": template.sha256,
        "count": count, "seed": seed,
        "scenes": [{"name": s.name, "file": f"{s.name}.yaml", "sha256": s.sha256,
                    **s.summary} for s in scenes],
    }
    if out.exists() and any(out.iterdir()):
        old = _read_family(out)
        same = old is not None and all(old.get(k) == meta[k] for k in
                                       ("site", "template_sha256", "count", "seed"))
        if not same:
            raise ConfigError(f"{out}: not empty and not this family (site {template.site}, "
                              f"count {count}, seed {seed}); choose a new folder")
    out.mkdir(parents=True, exist_ok=True)
    for s in scenes:
        with atomic_write(out / f"{s.name}.yaml", "w") as fh:
            fh.write(s.text)
    with atomic_write(out / FAMILY_FILE, "w") as fh:
        json.dump(meta, fh, indent=1)
        fh.write("\n")
    return out


def _read_family(out: Path) -> dict | None:
    p = out / FAMILY_FILE
    if not p.is_file():
        return None
    try:
        return json.loads(p.read_text())
    except (json.JSONDecodeError, OSError):
        return None


def family_balance(scenes: list[GeneratedScene]) -> dict[str, dict[str, int]]:
    """Per directed element: how many scenes walk it ``forward`` and ``reverse``."""
    out: dict[str, dict[str, int]] = {}
    for s in scenes:
        for e in s.summary["elements"]:
            if e["sense"]:
                d = out.setdefault(e["name"], {"forward": 0, "reverse": 0})
                d[e["sense"]] += 1
    return out


def scene_files(directory: str | os.PathLike) -> list[Path]:
    """The scene files of a family folder (or any folder of scene YAMLs), sorted."""
    d = Path(directory)
    if not d.is_dir():
        raise ConfigError(f"{d}: no such scenes folder")
    files = sorted(p for p in d.glob("*.yaml") if p.is_file())
    if not files:
        raise ConfigError(f"{d}: holds no scene files (*.yaml)")
    return files


def reverse_scene(data: dict) -> dict:
    """The circulation-reversed twin of a scene (a parsed scene YAML mapping).

    Every ``loop`` and ``path`` journey walks its steps in the opposite order (a path's
    explicit ``spawn`` moves to its new first point); back-and-forth journeys, queues, waits
    and standing people stay. For a family scene that is the same scene with every loop and
    path in the other sense: what a model that reads the clip must tell apart.
    """
    import copy

    out = copy.deepcopy(data)
    for g in out.get("groups", []):
        j = g.get("journey", {})
        if j.get("kind") in ("loop", "path"):
            j["steps"] = list(reversed(j["steps"]))
            if j["kind"] == "path" and "spawn" in g:
                first = j["steps"][0]
                if isinstance(first, dict) and "passage" in first:
                    a, b = first["passage"]
                    g["spawn"] = [(a[0] + b[0]) / 2, (a[1] + b[1]) / 2]
                elif isinstance(first, (list, str)):
                    g["spawn"] = first
                else:
                    del g["spawn"]
    if "description" in out:
        out["description"] = f"reversed circulation of: {out['description']}"
    return out
