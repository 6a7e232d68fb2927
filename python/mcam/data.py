"""Stores as xarray Datasets: acquisitions (``open_run``, and the arrays an in-memory
acquisition returns) and reconstructions (``open_recon``), with coordinates and units."""

from __future__ import annotations

import os
from typing import Any

import numpy as np
import xarray as xr

#: The per-camera-frame arrays of an acquisition, beside ``raw``.
PER_FRAME = ("complete", "timestamp_cycles", "exposure_s", "analogue_gain")

_CAMERA_DIMS = ("frame", "image_y", "image_x")


def _time_s(cycles: np.ndarray, hz: float) -> np.ndarray:
    """Each camera frame's start in seconds from the acquisition's first (NaN where none)."""
    cycles = np.asarray(cycles, dtype=np.uint64)
    seen = cycles > 0
    if not seen.any() or not hz > 0:
        return np.full(cycles.shape, np.nan)
    first = cycles[seen].min()
    out = (cycles.astype(np.float64) - float(first)) / hz
    out[~seen] = np.nan
    return out


def _with_coordinates(ds: xr.Dataset, hz: float) -> xr.Dataset:
    time = _time_s(ds["timestamp_cycles"].values, hz)
    ds = ds.assign_coords(
        time_s=(_CAMERA_DIMS, time, {"units": "s", "long_name": "camera frame start"}),
        image_y=("image_y", np.arange(ds.sizes["image_y"])),
        image_x=("image_x", np.arange(ds.sizes["image_x"])),
    )
    ds["raw"].attrs.setdefault("long_name", "raw Bayer pixels")
    ds["exposure_s"].attrs.setdefault("units", "s")
    return ds


def open_run(path: str | os.PathLike[str]) -> xr.Dataset:
    """An acquisition store (``mcam acquire``, ``Instrument.acquire(..., store=)``, ``mcam
    import``) as a lazily loaded Dataset: ``raw`` (uint8, ``frame, image_y, image_x, y, x``),
    the per-camera-frame ``complete``, ``timestamp_cycles``, ``exposure_s``,
    ``analogue_gain``, ``rows_received``, and the coordinate ``time_s`` (seconds from the
    first frame start, on the instrument's clock). ``attrs["mcam"]`` holds the store's
    attributes (plan, identity, geometry, account), ``attrs["plan"]`` the plan."""
    ds = xr.open_zarr(os.fspath(path), consolidated=False, zarr_format=3, chunks=None)
    meta: dict[str, Any] = dict(ds.attrs.get("mcam", {}))
    hz = float(meta.get("timestamp_hz") or meta.get("pixel_rate_hz") or 0.0)
    ds = _with_coordinates(ds, hz)
    ds.attrs["plan"] = meta.get("plan")
    ds.attrs["timestamp_hz"] = hz
    return ds


def run_dataset(arrays: dict[str, Any]) -> xr.Dataset:
    """The arrays of an in-memory acquisition as the Dataset :func:`open_run` gives."""
    variables = {"raw": (_CAMERA_DIMS + ("y", "x"), arrays["raw"])}
    for name in PER_FRAME:
        variables[name] = (_CAMERA_DIMS, arrays[name])
    variables["frame_id"] = (("frame",), arrays["frame_id"])
    hz = float(arrays["timestamp_hz"])
    ds = xr.Dataset(variables)
    ds = _with_coordinates(ds, hz)
    ds.attrs["plan"] = arrays["plan"]
    ds.attrs["account"] = arrays["account"]
    ds.attrs["timestamp_hz"] = hz
    return ds


def open_recon(path: str | os.PathLike[str]) -> xr.Dataset:
    """A reconstruction (``mcam reconstruct``) as one lazily loaded Dataset: ``height`` (mm,
    ``t, y, x``, NaN where fewer than two cameras see a point or no height stood out),
    ``confidence``, ``composite`` (``t, c, y, x``; uint8 RGB in the OME-Zarr layout, float
    in the plain one), ``views`` (how many cameras see each point), ``done`` (per frame), and
    the coordinates ``t`` (s), ``y`` and ``x`` (mm, pixel centres). ``attrs["recon"]`` holds
    the store's attributes (method, canvas, calibration, report)."""
    path = os.fspath(path)
    root = xr.open_zarr(path, zarr_format=3, chunks=None)
    recon = dict(root.attrs.get("recon", {}))
    if str(recon.get("format", "")).endswith("/1"):
        # The plain layout: every array at the root, as earlier versions wrote.
        ds = root
    else:
        height = xr.open_zarr(path, group="height", zarr_format=3, chunks=None)
        composite = xr.open_zarr(path, group="composite", zarr_format=3, chunks=None)
        own = [v for v in ("done", "views") if v in root]
        ds = xr.merge(
            [height[["height", "confidence"]], composite[["composite"]], root[own]],
            compat="override",
            join="override",
        )
    ds.attrs = {"recon": recon}
    return ds
