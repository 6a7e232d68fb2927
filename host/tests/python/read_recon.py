"""Open an `mcam reconstruct` store (OME-Zarr layout, `mcam-recon/2`) as its users do, with
napari's OME-Zarr reader (`ome-zarr`) and with xarray, and check it against what `mcam` wrote.

Usage: read_recon.py STORE EXPECT.json

EXPECT holds `canvas` (x0, y0, pixel_mm, width, height), `frames`, `levels`, `times` (each
frame's start, s), and `pixels`: a list of [frame, y, x, height] (null: NaN) and
`composite`: a list of [frame, channel, y, x, value 0-255].
Exits non-zero with a message naming the first mismatch.
"""

import json
import math
import os
import sys
import tempfile
import warnings

import numpy as np
import xarray as xr
from ome_zarr.io import parse_url
from ome_zarr.reader import Reader


def fail(msg: str) -> int:
    print(msg)
    return 1


def close(a: float, b: float, tol: float) -> bool:
    return abs(a - b) <= tol


def check_image(store: str, name: str, expect: dict) -> str | None:
    """The OME-Zarr image `name`: its axes, levels, scale and translation, dtype."""
    loc = parse_url(os.path.join(store, name))
    if loc is None:
        return f"{name}: ome-zarr does not recognise it as a Zarr location"
    nodes = list(Reader(loc)())
    if not nodes:
        return f"{name}: ome-zarr found no image"
    node = nodes[0]
    meta = node.metadata
    axes = meta.get("axes") or []
    want = ["t", "y", "x"] if name == "height" else ["t", "c", "y", "x"]
    if [a["name"] for a in axes] != want:
        return f"{name}: axes {axes}"
    units = {a["name"]: a.get("unit") for a in axes}
    if units["t"] != "second" or units["y"] != "millimeter" or units["x"] != "millimeter":
        return f"{name}: units {units}"
    c = expect["canvas"]
    if len(node.data) != expect["levels"]:
        return f"{name}: {len(node.data)} levels, expected {expect['levels']}"
    for k, level in enumerate(node.data):
        f = 2**k
        shape = (expect["frames"],) + ((3,) if name == "composite" else ()) + (
            -(-c["height"] // f),
            -(-c["width"] // f),
        )
        if tuple(level.shape) != shape:
            return f"{name} level {k}: shape {level.shape}, expected {shape}"
        transforms = meta["coordinateTransformations"][k]
        scale = next(t["scale"] for t in transforms if t["type"] == "scale")
        shift = next(t["translation"] for t in transforms if t["type"] == "translation")
        p = c["pixel_mm"] * f
        if not close(scale[-1], p, 1e-6) or not close(scale[-2], p, 1e-6):
            return f"{name} level {k}: scale {scale}, expected {p} mm"
        if not close(shift[-1], c["x0"] + p / 2, 1e-4) or not close(
            shift[-2], c["y0"] + p / 2, 1e-4
        ):
            return f"{name} level {k}: translation {shift}"
    dtype = node.data[0].dtype
    if dtype != (np.float32 if name == "height" else np.uint8):
        return f"{name}: dtype {dtype}"
    return None


def main() -> int:
    store, expect_path = sys.argv[1], sys.argv[2]
    with open(expect_path) as f:
        expect = json.load(f)
    for name in ["height", "composite"]:
        why = check_image(store, name, expect)
        if why:
            return fail(why)
    c = expect["canvas"]
    # The consolidated metadata is there: xarray opens without falling back (a warning).
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        ds = xr.open_zarr(store, group="height")
        comp = xr.open_zarr(store, group="composite")
        root = xr.open_zarr(store)
    for d, name in [(ds, "height"), (comp, "composite")]:
        if d[name].attrs.get("long_name") is None:
            return fail(f"{name} has no long_name")
    if ds.height.attrs.get("units") != "mm":
        return fail(f"height units {ds.height.attrs}")
    for axis, units in [("t", "s"), ("y", "mm"), ("x", "mm")]:
        if ds[axis].attrs.get("units") != units:
            return fail(f"coordinate {axis}: units {ds[axis].attrs}")
    x = ds.x.values
    if len(x) != c["width"] or not close(x[0], c["x0"] + c["pixel_mm"] / 2, 1e-9):
        return fail(f"x coordinate {x[:3]}")
    if not close(x[1] - x[0], c["pixel_mm"], 1e-9):
        return fail("x coordinate step")
    if not np.allclose(ds.t.values, expect["times"], atol=1e-9, equal_nan=True):
        return fail(f"t {ds.t.values}, expected {expect['times']}")
    # NaN where no camera pair saw a point; a height where mcam found one.
    views = root.views.values
    h0 = ds.height.isel(t=0).values
    if not np.isnan(h0[views < 2]).all():
        return fail("a height where fewer than two cameras see")
    if np.isnan(h0).all() or not np.isnan(h0).any():
        return fail(f"NaN fraction {np.isnan(h0).mean()}")
    for fr, y, xx, value in expect["pixels"]:
        got = float(ds.height.values[fr, y, xx])
        if value is None:
            if not math.isnan(got):
                return fail(f"height[{fr},{y},{xx}] = {got}, expected NaN")
        elif not close(got, value, 1e-6):
            return fail(f"height[{fr},{y},{xx}] = {got}, expected {value}")
    for fr, ch, y, xx, value in expect["composite"]:
        got = int(comp.composite.values[fr, ch, y, xx])
        if got != value:
            return fail(f"composite[{fr},{ch},{y},{xx}] = {got}, expected {value}")
    if root.done.values.tolist() != [True] * expect["frames"]:
        return fail(f"done {root.done.values}")
    # Array attributes are plain (no `_zarrs`): a map exports to netCDF as it is.
    with tempfile.TemporaryDirectory() as tmp:
        out = os.path.join(tmp, "height.nc")
        ds.height.load().to_netcdf(out)
        back = xr.open_dataarray(out)
        if back.attrs.get("units") != "mm" or back.shape != ds.height.shape:
            return fail("the height map did not round-trip through netCDF")
        back.close()
    print(
        f"ok: {expect['frames']} frames of {c['width']}x{c['height']}, {expect['levels']} levels, "
        f"{np.isnan(h0).mean():.0%} NaN"
    )
    return 0


if __name__ == "__main__":
    sys.exit(main())
