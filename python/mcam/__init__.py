"""The MCAM / 3D-RAPID host in Python.

Drive the instrument (or its simulator), acquire into Zarr stores or into memory, read stores
as xarray Datasets with coordinates, and run the analysis the ``mcam`` command runs::

    import mcam

    cam = mcam.Instrument("sim:3x2")          # the simulated array, 3 rows x 2 columns
    cam.apply("60fps", exposure_ms=4)
    run = cam.acquire(3, store="run.zarr")    # an xarray Dataset over the store
    cal = mcam.calibrate("target.zarr", "calib.json")
    mcam.reconstruct("run.zarr", "calib.json", "recon.zarr", method="direct")
    recon = mcam.open_recon("recon.zarr")     # height (mm, NaN where unseen), composite

Everything is the Rust host library underneath (``mcam._mcam``): the same planner, drivers,
stores and reconstruction as the command line, with the same options and the same errors
(``McamError`` for failures, ``ValueError`` for options that cannot be used).
"""

from ._mcam import McamError, __version__, modes, plan
from .analysis import (
    calibrate,
    evaluate,
    evaluate_help,
    evaluate_tracks,
    reconstruct,
    reconstruct_help,
    track,
    track_help,
)
from .data import open_recon, open_run
from .instrument import Instrument
from .mda import acquire_mda, mda_plan

__all__ = [
    "Instrument",
    "McamError",
    "__version__",
    "acquire_mda",
    "calibrate",
    "evaluate",
    "evaluate_help",
    "evaluate_tracks",
    "mda_plan",
    "modes",
    "open_recon",
    "open_run",
    "plan",
    "reconstruct",
    "reconstruct_help",
    "track",
    "track_help",
]
