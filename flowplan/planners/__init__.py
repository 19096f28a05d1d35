"""Planners on a :class:`~flowplan.costmap.Costmap`: grid A* and OMPL (see :func:`flowplan.plan`).

They return results and never log or plot (:mod:`flowplan.viz` draws them).
"""

from flowplan.planners.astar import GridSearchResult, astar_cells
from flowplan.planners.ompl_backend import OMPL_PLANNERS, plan_ompl

__all__ = ["OMPL_PLANNERS", "GridSearchResult", "astar_cells", "plan_ompl"]
