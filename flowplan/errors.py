"""The exception hierarchy of :mod:`flowplan`.

Every error that flowplan raises on bad input is a :class:`FlowPlanError`, so a caller (and the
``flowplan`` CLI) can catch the package's own errors without catching programming mistakes.
The classes also derive from the builtin they refine (``ValueError``, ``LookupError``), so code
written against the builtins keeps working. Errors raised by :mod:`egomod` while loading maps
and MoDs (:class:`egomod.errors.EgoModError`) pass through unchanged.
"""

from __future__ import annotations


class FlowPlanError(Exception):
    """Base class of every error raised by :mod:`flowplan` on bad input."""


class InvalidArgumentError(FlowPlanError, ValueError):
    """An argument has a wrong value, shape or type (the message names it)."""


class WeightsError(InvalidArgumentError):
    """A :class:`~flowplan.costmap.CostWeights` value is negative, out of range or unknown."""


class ModMismatchError(InvalidArgumentError):
    """A Map of Dynamics does not fit the map it is combined with (grid, extent, histograms)."""


class OutOfMapError(InvalidArgumentError):
    """A start, goal or path point lies outside the costmap's grid."""


class BlockedError(InvalidArgumentError):
    """A start or goal lies in a lethal cell (obstacle, inflation or unknown space)."""


class UnknownPlaceError(FlowPlanError, LookupError):
    """A place name that the costmap's site does not define (the message lists the known)."""

    def __str__(self) -> str:  # LookupError subclasses like KeyError would quote the message
        return str(self.args[0]) if self.args else ""


class NoPathError(FlowPlanError):
    """No collision-free path joins start and goal (or none was found in the time budget)."""


class PlannerError(FlowPlanError):
    """A planner name is unknown, or a planner backend failed."""


class ViewerError(FlowPlanError):
    """The rerun viewer could not be started (no executable, no display, ...)."""
