"""Plan A → B and back on the shipped office with its Map of Dynamics, and look at both routes.

The crowd circulates through the office in a loop (into the corridor by the west door, back
into the room by the east door). Going A → B with the flow takes the short west door; coming
back B → A, the planner avoids walking against the stream and takes the east door.

    python examples/plan_office.py                      # table + office_routes.png/.rrd
    python examples/plan_office.py --planner bitstar    # the same with an OMPL planner
    python examples/plan_office.py --spawn              # open the rerun viewer
"""

from __future__ import annotations

import argparse
from pathlib import Path

from egomod.mod import MapOfDynamics
from egomod.paths import resolve_site
from flowplan import PLANNERS, Costmap, compare, viz


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    p.add_argument("--planner", default="astar", choices=PLANNERS)
    p.add_argument("--out", type=Path, default=Path("."), help="folder for the PNG and .rrd")
    p.add_argument("--spawn", action="store_true", help="also open a rerun viewer")
    args = p.parse_args()

    site = resolve_site("office")
    cm = Costmap.from_map(site, mod=MapOfDynamics.load(site / "mod.npz"))
    comparison = compare(cm, "A", "B", planner=args.planner)
    print(comparison.table())

    title = f"office, {args.planner}: A → B and B → A"
    png = viz.plot_routes(args.out / "office_routes.png", cm, comparison.routes, title=title)
    rrd = viz.save_rrd(args.out / "office_routes.rrd", cm, comparison.routes, title=title,
                       spawn=args.spawn)
    print(f"wrote {png} and {rrd} (view it with: rerun {rrd})")


if __name__ == "__main__":
    main()
