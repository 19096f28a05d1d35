"""Readers and writers of external Map-of-Dynamics formats, and their registration on a map.

One module per format, each with a reader and a writer (the tests round-trip them):

* :mod:`egomod.formats.cliff`: CLiFF-map XML (per-location semi-wrapped normal mixtures);
* :mod:`egomod.formats.intensity`: intensity XML (a value per grid cell);
* :mod:`egomod.formats.histogram_csv`: 8-bin (or B-bin) histograms per cell as CSV.

:mod:`egomod.formats.registration` turns them into a :class:`~egomod.mod.MapOfDynamics` on a
grid aligned with a nav2 map (``egomod mod import``). Errors are
:class:`~egomod.errors.ImportFormatError`, one line naming the file.
"""

from egomod.formats.cliff import CliffMap, read_cliff, write_cliff
from egomod.formats.histogram_csv import HistogramTable, read_histogram_csv, write_histogram_csv
from egomod.formats.intensity import IntensityMap, read_intensity, write_intensity
from egomod.formats.registration import (
    alignment_offset,
    cliff_to_mod,
    histograms_to_mod,
    mod_grid_for_map,
)

__all__ = [
    "CliffMap",
    "HistogramTable",
    "IntensityMap",
    "alignment_offset",
    "cliff_to_mod",
    "histograms_to_mod",
    "mod_grid_for_map",
    "read_cliff",
    "read_histogram_csv",
    "read_intensity",
    "write_cliff",
    "write_histogram_csv",
    "write_intensity",
]
