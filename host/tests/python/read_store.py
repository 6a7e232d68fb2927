"""Open an `mcam` Zarr store with zarr-python and check it against what the test expects.

Usage: read_store.py STORE EXPECT.json

EXPECT holds `frames`, `grid` [rows, cols], `size` [width, height], `complete` (nested lists,
frame x image_y x image_x), and `pixels`: a list of [frame, image_y, image_x, y, x, value].
Exits non-zero with a message naming the first mismatch.
"""

import json
import sys

import numpy as np
import zarr


def main() -> int:
    store, expect_path = sys.argv[1], sys.argv[2]
    with open(expect_path) as f:
        expect = json.load(f)
    root = zarr.open_group(store, mode="r")
    raw = root["raw"]
    rows, cols = expect["grid"]
    width, height = expect["size"]
    shape = (expect["frames"], rows, cols, height, width)
    if raw.shape != shape:
        print(f"raw shape {raw.shape}, expected {shape}")
        return 1
    if raw.dtype != np.uint8:
        print(f"raw dtype {raw.dtype}, expected uint8")
        return 1
    dims = list(raw.metadata.dimension_names or [])
    if dims != ["frame", "image_y", "image_x", "y", "x"]:
        print(f"raw dimension names {dims}")
        return 1
    # raw's frame dimension is the count of whole snapshots; after a crash the bookkeeping
    # arrays may be one longer.
    complete = root["complete"][...]
    if complete.shape[0] not in (shape[0], shape[0] + 1):
        print(f"complete has {complete.shape[0]} frames, raw {shape[0]}")
        return 1
    complete = complete[: shape[0]]
    if complete.dtype != np.bool_ or complete.tolist() != expect["complete"]:
        print(f"complete {complete.tolist()}, expected {expect['complete']}")
        return 1
    for fr, gy, gx, y, x, value in expect["pixels"]:
        got = int(raw[fr, gy, gx, y, x])
        if got != value:
            print(f"pixel {(fr, gy, gx, y, x)} = {got}, expected {value}")
            return 1
    attrs = root.attrs["mcam"]
    # A store whose writer was killed never recorded its final count: the shape is the truth.
    if attrs.get("frames_written") != expect.get("frames_written", expect["frames"]):
        print(f"frames_written {attrs.get('frames_written')}")
        return 1
    ts = root["timestamp_cycles"][: shape[0]]
    if ts.shape != shape[:3] or ts.dtype != np.uint64:
        print(f"timestamp_cycles {ts.shape} {ts.dtype}")
        return 1
    print(f"ok: {shape}, {int(complete.sum())} complete camera frames")
    return 0


if __name__ == "__main__":
    sys.exit(main())
