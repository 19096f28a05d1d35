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
has both; version 4 (the default) also takes each blob's foot where the walker is at the frame
(``current_foot``) and no longer moves the mask a pixel down and right (``shifted_opening``).
Each check is also switched off alone from version 4. Prints the table and appends it to
``benchmarks/RESULTS.md``::

    python benchmarks/egoflow_empty_drives.py --sites office hospital
"""

from __future__ import annotations

import argparse
import sys
import time

import numpy as np
from results import append_results, markdown_table

from egomod.encoders.egoflow import VERSION_2_CHECKS, VERSION_3_KEYS
from egomod.paths import maps_dir
from egomod.sim.routes import drive, load_routes

VARIANTS = {
    "version 2 (neither check)": {**VERSION_3_KEYS, **VERSION_2_CHECKS},
    "version 3 (both checks)": VERSION_3_KEYS,
    "version 4 without check_visibility": {"check_visibility": False},
    "version 4 without check_foot": {"check_foot": False},
    "version 4 (the default)": {},
}
"""The encoder configs compared (keys over version 4's defaults)."""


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
    """Rows: per variant, false flow detections in all, per clip, and clips with any."""
    from egomod.encoders import make_encoder

    encs = {v: make_encoder("egoflow", site=site, **keys) for v, keys in VARIANTS.items()}
    renderer = next(iter(encs.values()))._renderer
    found = {v: [] for v in VARIANTS}
    for poses in clips:
        clip = np.stack([renderer.render(p) for p in poses])
        for v, enc in encs.items():
            found[v].append(len(enc.flow_detections(clip, poses)))
    rows = []
    for v in VARIANTS:
        n = np.array(found[v])
        rows.append((site, len(clips), v, int(n.sum()), f"{n.mean():.2f}",
                     f"{np.mean(n > 0):.0%}"))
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
            + markdown_table(["site", "clips", "egoflow", "false detections", "per clip",
                              "clips with any"], rows))
    print(body)
    if not args.no_append:
        append_results("egoflow: false detections on empty drives (egoflow_empty_drives.py)",
                       body)
    return 0


if __name__ == "__main__":
    sys.exit(main())
