"""egomod: Maps of Dynamics from detections, and EgoMoD, which predicts them from one clip.

>>> from egomod.grid import GridSpec
>>> from egomod.mod import MapOfDynamics, read_trajectories
>>> g = GridSpec(origin=(0.0, 0.0), resolution=0.3, shape=(40, 60))
>>> mod = MapOfDynamics.from_detections([1.0], [1.0], [0.0], grid=g)
>>> float(mod.flow.sum())
1.0

Modules: :mod:`egomod.grid` (the grid convention), :mod:`egomod.mod` (MoDs),
:mod:`egomod.maps` (nav2 maps, places, sites), :mod:`egomod.sim` (crowds, robot, renderer,
detections, dataset), :mod:`egomod.encoders`, :mod:`egomod.model`, :mod:`egomod.losses`,
:mod:`egomod.train`, :mod:`egomod.predict`, :mod:`egomod.metrics`, :mod:`egomod.baselines`,
:mod:`egomod.evaluate`; plots and rerun logs in :mod:`egomod.viz`. See the README.
"""

__version__ = "0.1.0"
