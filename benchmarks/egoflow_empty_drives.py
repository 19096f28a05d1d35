"""How many people does ``egoflow`` see where there is nobody?

The robot drives every route of a site (``maps/<site>/routes.yaml``, 0.8 m/s, once, loop
routes round once) through the empty site; its clips (8 frames over 2 s, one clip per second
of driving) are rendered with nobody there and encoded with ``egoflow``'s residual mask under
its two checks (egomod/encoders/egoflow.py), on and off:

* ``check_visibility``: a pixel is compared with a neighbour frame only where the static point
  it sees is visible from that frame's pose (not a pixel the robot's motion uncovers);
* ``check_foot``: a blob counts only where its floor point is not behind the wall or furniture
  the map puts at its lowest pixel.

Every flow detection here is a false one. Version 2 of the encoder had neither check; version 3
(the default) has both. Prints the table and appends it to ``benchmarks/RESULTS.md``::

    python benchmarks/egoflow_empty_drives.py --sites office hospital
"""

from __future__ import annotations

import argparse
import sys
import time

import numpy as np
from results import append_results, markdown_table

from egomod.paths import maps_dir
from egomod.sim.routes import drive, load_routes

CHECKS = ((False, False), (True, False), (False, True), (True, True))
"""``(check_visibility, check_foot)`` pairs compared; the first is version 2, the last the
default."""


def empty_clips(site: str, *, frames: int = 8, clip_s: float = 2.0, stride_s: float = 1.0
                ) -> np.ndarray:
    """``(K, frames, 7)`` robot poses of clips along every route of ``site``, driven once."""
    routes = load_routes(maps_dir() / site / "routes.yaml").values()
    dt = clip_s / frames
    out = []
    for route in routes:
        _, poses = drive(route, speed=0.8, dt=dt, loop=False)
        step = round(stride_s / dt)
        out += [poses[s:s + frames] for s in range(0, len(poses) - frames + 1, step)]
    return np.stack(out)


def count(site: str, clips: np.ndarray) -> list[tuple]:
    """Rows: per check pair, false flow detections in all, per clip, and clips with any."""
    from egomod.encoders import make_encoder

    encs = {c: make_encoder("egoflow", site=site, check_visibility=c[0], check_foot=c[1])
            for c in CHECKS}
    renderer = encs[CHECKS[0]]._renderer
    found = {c: [] for c in CHECKS}
    for poses in clips:
        clip = np.stack([renderer.render(p) for p in poses])
        for c, enc in encs.items():
            found[c].append(len(enc.flow_detections(clip, poses)))
    rows = []
    for c in CHECKS:
        n = np.array(found[c])
        rows.append((site, len(clips), "on" if c[0] else "off", "on" if c[1] else "off",
                     int(n.sum()), f"{n.mean():.2f}", f"{np.mean(n > 0):.0%}"))
    return rows


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--sites", nargs="+", default=["office", "hospital"])
    ap.add_argument("--no-append", action="store_true")
    args = ap.parse_args()
    t0 = time.perf_counter()
    rows = []
    for site in args.sites:
        rows += count(site, empty_clips(site))
    body = (f"Clips of 8 frames over 2 s, one per second of driving every route once at "
            f"0.8 m/s, rendered with nobody there; {time.perf_counter() - t0:.0f} s.\n\n"
            + markdown_table(["site", "clips", "check_visibility", "check_foot",
                              "false detections", "per clip", "clips with any"], rows))
    print(body)
    if not args.no_append:
        append_results("egoflow: false detections on empty drives (egoflow_empty_drives.py)",
                       body)
    return 0


if __name__ == "__main__":
    sys.exit(main())
