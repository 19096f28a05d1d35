"""CLiFF-map XML (Kucner et al.; the format of the Örebro CLiFF-map tools and planners).

Layout (as in the maps shipped with the Örebro planners, e.g. ``cliffmaps/map1a.xml`` of
``cliff_planners``, read by ``cliffmap_ros``'s ``CLiFFMap::readFromXML``)::

    <map version="0.1">
      <parameters>
        <x_min/> <x_max/> <y_min/> <y_max/> <step/> <radious/> <wind/>
      </parameters>
      <locations>
        <location>
          <id/> <p/> <q/>                    motion ratio, observation ratio (may be empty)
          <pose><x/><y/></pose>              [m]
          <distribution>                     zero or more semi-wrapped normal components
            <Cluster/>                       (optional, ignored)
            <P/>                             mixing weight
            <M><th/><r/></M>                 mean heading [rad], mean speed [m/s]
            <Cov><e_11/><e_12/><e_21/><e_22/></Cov>   covariance of (θ, r)
          </distribution>
        </location>
      </locations>
    </map>

``radious`` is the spelling of the format. An empty ``<p>`` reads as 1 (motion assumed) and an
empty ``<q>`` as 0; both are kept in the result. Every refusal is one line naming the file and
the location id.
"""

from __future__ import annotations

import os
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from egomod.errors import ImportFormatError, InvalidArgumentError
from egomod.formats._xml import fmt, number, parse
from egomod.io import atomic_write
from egomod.mixture import Mixture

__all__ = ["CliffMap", "read_cliff", "write_cliff"]

PARAMETERS = ("x_min", "x_max", "y_min", "y_max", "step", "radious", "wind")
"""The ``<parameters>`` children, in file order."""


@dataclass(frozen=True, eq=False)
class CliffMap:
    """A CLiFF-map: its parameters and its locations' mixtures.

    Attributes
    ----------
    parameters : dict[str, float]
        ``x_min x_max y_min y_max step radious wind`` (those present in the file).
    mixture : egomod.mixture.Mixture
        Per location (in file order): ``ids``, ``xy``, ``p``, ``q`` and the components
        (``weight`` = P, ``heading`` = th, ``speed`` = r, ``cov``); ``cell_location`` is empty
        ``(0, 0)`` until the map is registered on a grid (:mod:`egomod.formats.registration`).
    source : str or None
        The file read.
    """

    parameters: dict = field(default_factory=dict)
    mixture: Mixture | None = None
    source: str | None = None

    @property
    def n_locations(self) -> int:
        return int(self.mixture.ids.size)

    @classmethod
    def from_components(cls, locations, parameters=None, source=None) -> CliffMap:
        """Build from ``[(id, x, y, p, q, [(P, th, r, (e11, e12, e21, e22)), ...]), ...]``."""
        locations = list(locations)
        k = max([len(loc[5]) for loc in locations] + [1])
        n = len(locations)
        w = np.zeros((n, k))
        th = np.zeros((n, k))
        r = np.zeros((n, k))
        cov = np.tile(np.eye(2), (n, k, 1, 1))
        ids = np.zeros(n, np.int64)
        xy = np.zeros((n, 2))
        p = np.ones(n)
        q = np.zeros(n)
        for a, (lid, x, y, pp, qq, comps) in enumerate(locations):
            ids[a], xy[a], p[a], q[a] = lid, (x, y), pp, qq
            for b, (P, t, s, c) in enumerate(comps):
                w[a, b], th[a, b], r[a, b] = P, t, s
                cov[a, b] = np.reshape(c, (2, 2))
        mixture = Mixture(cell_location=np.zeros((0, 0), np.int64), weight=w, heading=th,
                          speed=r, cov=cov, p=p, q=q, xy=xy, ids=ids)
        return cls(parameters=dict(parameters or {}), mixture=mixture, source=source)


def read_cliff(path: str | os.PathLike) -> CliffMap:
    """Read a CLiFF-map XML file (see the module docstring for the layout).

    Raises
    ------
    ImportFormatError
        One line naming the file (and the location id) for a missing file, XML that is not
        well-formed, a missing or non-numeric field, a negative weight, a covariance that is
        not symmetric positive definite, a ratio outside ``[0, 1]``, a duplicate id or a
        location outside the declared ``x_min … y_max``.
    """
    path = Path(path)
    root = parse(path, "CLiFF-map")
    if root.tag != "map":
        raise ImportFormatError(f"{path}: the root element is <{root.tag}>, not a CLiFF-map's "
                                "<map>")
    params_el = root.find("parameters")
    params: dict[str, float] = {}
    if params_el is not None:
        for name in PARAMETERS:
            if params_el.find(name) is not None:
                params[name] = number(path, params_el, name, "<parameters>", empty=float("nan"))
    locs_el = root.find("locations")
    if locs_el is None:
        raise ImportFormatError(f"{path}: no <locations> element")
    locations = []
    seen: set[int] = set()
    for n, loc in enumerate(locs_el.findall("location"), start=1):
        where = f"location #{n}"
        lid = int(number(path, loc, "id", where, integer=True))
        where = f"location id {lid}"
        if lid in seen:
            raise ImportFormatError(f"{path}: {where} appears twice")
        seen.add(lid)
        p = number(path, loc, "p", where, empty=1.0)
        q = number(path, loc, "q", where, empty=0.0)
        pose = loc.find("pose")
        if pose is None:
            raise ImportFormatError(f"{path}: {where} lacks <pose>")
        x = number(path, pose, "x", where + " <pose>")
        y = number(path, pose, "y", where + " <pose>")
        comps = []
        for c, dist in enumerate(loc.findall("distribution")):
            dw = f"{where} distribution {c}"
            m = dist.find("M")
            cv = dist.find("Cov")
            if m is None or cv is None:
                raise ImportFormatError(f"{path}: {dw} lacks <{'M' if m is None else 'Cov'}>")
            comps.append((number(path, dist, "P", dw), number(path, m, "th", dw + " <M>"),
                          number(path, m, "r", dw + " <M>"),
                          tuple(number(path, cv, e, dw + " <Cov>")
                                for e in ("e_11", "e_12", "e_21", "e_22"))))
        locations.append((lid, x, y, p, q, comps))
    if not locations:
        raise ImportFormatError(f"{path}: no <location> in <locations>")
    try:
        cmap = CliffMap.from_components(locations, params, source=str(path))
    except InvalidArgumentError as exc:
        msg = str(exc).removeprefix("mixture ")
        raise ImportFormatError(f"{path}: {msg}") from None
    _check_bounds(path, cmap)
    return cmap


def first_outside(xy: np.ndarray, bounds, slack: float) -> int | None:
    """Index of the first location ``xy`` (n, 2) [m] outside ``bounds`` ``(x_min, y_min,
    x_max, y_max)`` by more than ``slack`` [m], or None."""
    out = ((xy[:, 0] < bounds[0] - slack) | (xy[:, 0] > bounds[2] + slack)
           | (xy[:, 1] < bounds[1] - slack) | (xy[:, 1] > bounds[3] + slack))
    return int(np.argmax(out)) if np.any(out) else None


def _check_bounds(path: Path, cmap: CliffMap) -> None:
    """Refuse locations outside the declared bounds (by more than half a step)."""
    prm = cmap.parameters
    if not all(k in prm and np.isfinite(prm[k]) for k in ("x_min", "x_max", "y_min", "y_max")):
        return
    slack = 0.5 * prm.get("step", 0.0) if np.isfinite(prm.get("step", 0.0)) else 0.0
    xy = cmap.mixture.xy
    a = first_outside(xy, (prm["x_min"], prm["y_min"], prm["x_max"], prm["y_max"]),
                      slack + 1e-9)
    if a is not None:
        raise ImportFormatError(
            f"{path}: location id {int(cmap.mixture.ids[a])} at ({xy[a, 0]:g}, {xy[a, 1]:g}) m "
            f"is outside the file's own bounds x [{prm['x_min']:g}, {prm['x_max']:g}] "
            f"y [{prm['y_min']:g}, {prm['y_max']:g}] m")


def write_cliff(path: str | os.PathLike, cmap: CliffMap) -> Path:
    """Write ``cmap`` as CLiFF-map XML (atomically); :func:`read_cliff` reads it back exactly.

    Padding components (weight 0 beyond a location's last real one) are not written.
    """
    path = Path(path)
    mx = cmap.mixture
    out = ['<?xml version="1.0" encoding="utf-8"?>', '<map version="0.1">', "  <parameters>"]
    for name in PARAMETERS:
        if name in cmap.parameters:
            out.append(f"    <{name}>{fmt(cmap.parameters[name])}</{name}>")
    out += ["  </parameters>", "  <locations>"]
    for a in range(mx.ids.size):
        out += ["    <location>", f"      <id>{int(mx.ids[a])}</id>",
                f"      <p>{fmt(mx.p[a])}</p>", f"      <q>{fmt(mx.q[a])}</q>",
                f"      <pose><x>{fmt(mx.xy[a, 0])}</x><y>{fmt(mx.xy[a, 1])}</y></pose>"]
        live = np.flatnonzero(mx.weight[a] > 0)
        last = int(live[-1]) + 1 if live.size else 0
        for b in range(last):
            c = mx.cov[a, b]
            out += ["      <distribution>", f"        <P>{fmt(mx.weight[a, b])}</P>",
                    f"        <M><th>{fmt(mx.heading[a, b])}</th><r>{fmt(mx.speed[a, b])}</r>"
                    "</M>",
                    f"        <Cov><e_11>{fmt(c[0, 0])}</e_11><e_12>{fmt(c[0, 1])}</e_12>"
                    f"<e_21>{fmt(c[1, 0])}</e_21><e_22>{fmt(c[1, 1])}</e_22></Cov>",
                    "      </distribution>"]
        out.append("    </location>")
    out += ["  </locations>", "</map>", ""]
    with atomic_write(path, "w") as fh:
        fh.write("\n".join(out))
    return path
