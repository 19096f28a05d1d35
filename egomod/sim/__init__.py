"""Simulation for training: crowds on JuPedSim (:mod:`egomod.sim.crowd`) driven by scenes given
as data (:mod:`egomod.sim.scene`, ``maps/<site>/scenes/*.yaml``), and the modules that turn
them into a dataset (robot routes, rendering, cameras, detections).

The crowd and scene names below are imported lazily, so that ``import egomod.sim.<module>``
does not pay for JuPedSim.
"""

from __future__ import annotations

from typing import Any

_EXPORTS = {
    "Trajectories": "egomod.sim.crowd",
    "simulate": "egomod.sim.crowd",
    "Scene": "egomod.sim.scene",
    "load_scene": "egomod.sim.scene",
    "parse_scene": "egomod.sim.scene",
    "list_scenes": "egomod.sim.scene",
}

__all__ = sorted(_EXPORTS)


def __getattr__(name: str) -> Any:
    if name in _EXPORTS:
        import importlib

        return getattr(importlib.import_module(_EXPORTS[name]), name)
    raise AttributeError(f"module 'egomod.sim' has no attribute {name!r}")
