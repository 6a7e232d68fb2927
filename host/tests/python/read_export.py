"""Open a netCDF file `mcam export` wrote the way the paper's reference code opens its
recordings (`xr.open_dataset(path, chunks={'frame_number': 1})`, variable `mcam_data`), and
check it against the acquisition store it came from, read with zarr-python.

Usage: read_export.py FILE.nc STORE
Exits non-zero with a message naming the first mismatch.
"""

import sys

import numpy as np
import xarray as xr
import zarr


def leaves(prefix, value, out):
    if isinstance(value, dict):
        for k, v in value.items():
            leaves(f"{prefix}.{k}" if prefix else k, v, out)
    elif isinstance(value, (str, bool, int, float)):
        out[prefix] = value


def main() -> int:
    path, store = sys.argv[1], sys.argv[2]
    ds = xr.open_dataset(path, chunks={"frame_number": 1})
    root = zarr.open_group(store, mode="r")
    raw = root["raw"]
    data = ds["mcam_data"]
    dims = list(data.dims)
    if dims != ["frame_number", "image_y", "image_x", "y", "x"]:
        print(f"dims {dims}")
        return 1
    if data.dtype != np.uint8:
        print(f"mcam_data dtype {data.dtype}, expected uint8")
        return 1
    if data.shape != raw.shape:
        print(f"shape {data.shape}, the store's {raw.shape}")
        return 1
    if data.chunks is None or data.chunks[0] != (1,) * data.shape[0]:
        print(f"chunks {data.chunks}: the frame_number chunking did not take")
        return 1
    for f in range(data.shape[0]):
        if not np.array_equal(data[f].values, raw[f]):
            print(f"frame {f} differs from the store")
            return 1
    attrs = root.attrs["mcam"]
    hz = attrs["timestamp_hz"]
    cycles = root["timestamp_cycles"][: data.shape[0]]
    want = np.where(cycles > 0, cycles / hz, np.nan)
    if not np.allclose(ds["timestamp_s"].values, want, equal_nan=True, rtol=0, atol=1e-9):
        print("timestamp_s differs from timestamp_cycles / timestamp_hz")
        return 1
    complete = root["complete"][: data.shape[0]].astype(np.int8)
    if not np.array_equal(ds["complete"].values, complete):
        print("complete differs")
        return 1
    flat = {}
    leaves("", attrs, flat)
    for key, value in flat.items():
        got = ds.attrs.get(key)
        if isinstance(value, str):
            ok = got == value
        else:
            ok = got is not None and float(got) == float(value)
        if not ok:
            print(f"attribute {key}: {got!r}, the store's {value!r}")
            return 1
    print(f"ok: {data.shape}, {len(flat)} attributes")
    return 0


if __name__ == "__main__":
    sys.exit(main())
