"""Write an MCAM recording as other software would, independently of `sensor-sim`: a flat
calibration target and gauge blocks drawn through an ideal pinhole model (numpy ray casting),
raw Bayer uint8 frames shaped (frame, image_y, image_x, y, x), in netCDF-4 and Zarr.

Usage: make_recording.py OUT_DIR

Writes into OUT_DIR:
- instrument.toml: the nominal instrument (what a user would write for `mcam import`);
- target.nc: one frame of the flat textured target (netCDF-4, variable `mcam_data`), plus
  variables for the error tests: `as_float` (float32), `four_d` (rank 4);
- blocks.nc and blocks.zarr: two frames of four gauge blocks on the same target (a Zarr v3
  group holding `mcam_data`, chunked (1, 1, 2, 100, 128), zstd);
- target_v2.zarr: the target as a bare Zarr v2 array, chunked (1, 2, 1, 384, 256);
- target_classic.nc: the target in classic netCDF (int8 with `_Unsigned = "true"`);
- truth.json: the true camera poses and the blocks.

Conventions (those of the instrument file): frame columns grow with object x, rows with object
y; camera (row, col) looks straight down from ((col - (cols-1)/2) pitch + dx, (row -
(rows-1)/2) pitch + dy, H + dz) with H = f (1 + 1/M), rotated by `roll` about its axis; its
array pixel (px, py) sees the direction ((px - W/2) p / v, (py - H/2) p / v, -1) with v =
f (1 + M); a frame pixel (i, j) bins array pixels crop + (i, j) * binning over binning^2.
"""

import json
import os
import sys

import netCDF4
import numpy as np
import zarr

ROWS, COLS = 2, 3
PITCH = 13.5
FOCAL = 26.23
MAG = 0.1146
PIXEL = 1.1e-3
ARRAY = (4208, 3120)
BINNING = 4
CROP = (1080, 792, 2048, 1536)  # x, y, width, height (centred)
FRAME = (CROP[2] // BINNING, CROP[3] // BINNING)  # 512 x 384
BAYER = "GBRG"
H_LENS = FOCAL * (1 + 1 / MAG)
V_IMAGE = FOCAL * (1 + MAG)

# (centre x, centre y, size, height), mm: in the column overlaps, where two cameras see.
BLOCKS = [
    (-6.75, -3.5, 4.0, 1.0),
    (6.75, -3.5, 4.0, 1.2),
    (-6.75, 3.5, 4.0, 1.4),
    (6.75, 3.5, 4.0, 1.1),
]

rng = np.random.default_rng(7)
# True poses: what calibration must find (the instrument file only gives camera (0, 1)'s dx).
POSES = [
    {
        "row": r,
        "col": c,
        "dx": float(rng.uniform(-0.3, 0.3)),
        "dy": float(rng.uniform(-0.3, 0.3)),
        "dz": float(rng.uniform(-0.4, 0.4)),
        "roll": float(np.deg2rad(rng.uniform(-0.4, 0.4))),
    }
    for r in range(ROWS)
    for c in range(COLS)
]

# Random texture (value noise in three octaves, 0.08 to 0.8 mm): a calibration target's
# pattern without periodicity, so that registration has one answer.
OCTAVES = [(0.08, 0.5), (0.25, 0.35), (0.8, 0.25)]
LATTICE = 1024
GRIDS = [rng.uniform(-1, 1, (4, LATTICE, LATTICE)) for _ in OCTAVES]
# A warm sample: red brightest, blue darkest (the test checks the colours survive).
BASE = np.array([0.62, 0.48, 0.30])


def value_noise(grid, x, y, spacing):
    """Smoothly interpolated lattice values (grid: (channels, L, L)), wrapping around."""
    gx, gy = x / spacing, y / spacing
    ix, iy = np.floor(gx).astype(np.int64), np.floor(gy).astype(np.int64)
    fx, fy = gx - ix, gy - iy
    fx, fy = fx * fx * (3 - 2 * fx), fy * fy * (3 - 2 * fy)
    x0, x1 = np.mod(ix, LATTICE), np.mod(ix + 1, LATTICE)
    y0, y1 = np.mod(iy, LATTICE), np.mod(iy + 1, LATTICE)
    top = grid[:, y0, x0] * (1 - fx) + grid[:, y0, x1] * fx
    bottom = grid[:, y1, x0] * (1 - fx) + grid[:, y1, x1] * fx
    return top * (1 - fy) + bottom * fy


def texture(x, y, seed):
    """RGB (3, ...) in 0..1 at object points; `seed` moves the pattern (block tops differ)."""
    x = x + np.asarray(seed) * 17.3
    t = sum(w * value_noise(g, x, y, sp) for g, (sp, w) in zip(GRIDS, OCTAVES))
    # A shared luminance pattern (channel 3) with some colour variation.
    lum = t[3]
    rgb = BASE[:, None, None] * (1 + 0.9 * lum[None] + 0.25 * t[:3])
    return np.clip(rgb, 0, 1)


def render(pose, blocks, noise_seed):
    """One camera's raw Bayer frame (uint8, FRAME[1] x FRAME[0])."""
    w, h = FRAME
    sub = 2  # samples per frame pixel per axis (binning averages the array pixels)
    i = (np.arange(w * sub) + 0.5) / sub
    j = (np.arange(h * sub) + 0.5) / sub
    px = CROP[0] + i * BINNING
    py = CROP[1] + j * BINNING
    xn = (px - ARRAY[0] / 2) * PIXEL / V_IMAGE
    yn = (py - ARRAY[1] / 2) * PIXEL / V_IMAGE
    xn, yn = np.meshgrid(xn, yn)
    cr, sr = np.cos(pose["roll"]), np.sin(pose["roll"])
    ax = cr * xn - sr * yn  # world direction (ax, ay, -1)
    ay = sr * xn + cr * yn
    lx = (pose["col"] - (COLS - 1) / 2) * PITCH + pose["dx"]
    ly = (pose["row"] - (ROWS - 1) / 2) * PITCH + pose["dy"]
    lz = H_LENS + pose["dz"]
    # The ray is (lx + ax (lz - z), ly + ay (lz - z), z); it first meets the highest surface.
    hit = np.zeros_like(xn)
    seed = np.zeros_like(xn)
    for b, (cx, cy, size, bh) in enumerate(blocks):
        top, bottom = np.full_like(xn, bh), np.zeros_like(xn)
        for a, l, c in ((ax, lx, cx), (ay, ly, cy)):
            lo, hi = c - size / 2, c + size / 2
            with np.errstate(divide="ignore", invalid="ignore"):
                z1 = lz - (lo - l) / a
                z2 = lz - (hi - l) / a
            zmin = np.where(a == 0, -np.inf, np.minimum(z1, z2))
            zmax = np.where(a == 0, np.inf, np.maximum(z1, z2))
            inside = (l + a * lz >= lo) & (l + a * lz <= hi)  # a == 0: always or never
            zmin = np.where((a == 0) & ~inside, np.inf, zmin)
            top = np.minimum(top, zmax)
            bottom = np.maximum(bottom, zmin)
        z = np.where(bottom <= top, top, 0.0)
        better = z > hit
        hit = np.where(better, z, hit)
        seed = np.where(better, b + 1, seed)
    x = lx + ax * (lz - hit)
    y = ly + ay * (lz - hit)
    rgb = texture(x, y, seed)
    # Block walls (hit below the block's top) are darker.
    tops = np.array([0.0] + [bb[3] for bb in blocks])[seed.astype(int)]
    rgb = rgb * np.where((seed > 0) & (hit < tops - 1e-9), 0.55, 1.0)
    # Vignetting, then binning (mean over the samples of each frame pixel).
    s = (xn / np.abs(xn).max()) ** 2 + (yn / np.abs(yn).max()) ** 2
    rgb = rgb * (1 - 0.12 * s)
    rgb = rgb.reshape(3, h, sub, w, sub).mean(axis=(2, 4))
    # Bayer GBRG: row 0 is G B G B, row 1 is R G R G.
    jj, ii = np.mgrid[0:h, 0:w]
    red = (ii % 2 == 0) & (jj % 2 == 1)
    blue = (ii % 2 == 1) & (jj % 2 == 0)
    channel = np.where(red, 0, np.where(blue, 2, 1))
    mosaic = np.take_along_axis(rgb, channel[None], axis=0)[0] * 255
    noise = np.random.default_rng(noise_seed).normal(0, 1.5, mosaic.shape)
    return np.clip(np.round(mosaic + noise), 0, 255).astype(np.uint8)


def recording(blocks, frames, seed):
    out = np.zeros((frames, ROWS, COLS, FRAME[1], FRAME[0]), np.uint8)
    for f in range(frames):
        for k, pose in enumerate(POSES):
            out[f, pose["row"], pose["col"]] = render(pose, blocks, seed + 100 * f + k)
    return out


def write_nc(path, data, extra=False):
    with netCDF4.Dataset(path, "w", format="NETCDF4") as nc:
        for name, n in zip(("frame", "image_y", "image_x", "y", "x"), data.shape):
            nc.createDimension(name, n)
        v = nc.createVariable(
            "mcam_data", "u1", ("frame", "image_y", "image_x", "y", "x"), zlib=True,
            chunksizes=(1, 1, 1, data.shape[3], data.shape[4]),
        )
        v[:] = data
        # The recording describes itself, as the reference's files do: `mcam import` checks
        # the instrument file against it.
        v.setncattr("bayer_pattern", BAYER)
        v.setncattr("binning", np.int32(BINNING))
        nc.setncattr("crop", np.array(CROP, dtype=np.int32))
        if extra:
            nc.createVariable("as_float", "f4", ("frame", "image_y", "image_x", "y", "x"))[:] = data
            nc.createVariable("four_d", "u1", ("image_y", "image_x", "y", "x"))[:] = data[0]


def write_classic_nc(path, data):
    """Classic netCDF (64-bit offsets) has no unsigned byte: int8 with `_Unsigned = "true"`."""
    with netCDF4.Dataset(path, "w", format="NETCDF3_64BIT_OFFSET") as nc:
        nc.set_auto_maskandscale(False)
        for name, n in zip(("frame", "image_y", "image_x", "y", "x"), data.shape):
            nc.createDimension(name, n)
        v = nc.createVariable("mcam_data", "i1", ("frame", "image_y", "image_x", "y", "x"))
        v.setncattr("_Unsigned", "true")
        v[:] = data.view(np.int8)


def main():
    out = sys.argv[1]
    os.makedirs(out, exist_ok=True)
    target = recording([], 1, 1)
    blocks = recording(BLOCKS, 2, 2)
    write_nc(os.path.join(out, "target.nc"), target, extra=True)
    write_nc(os.path.join(out, "blocks.nc"), blocks)
    write_classic_nc(os.path.join(out, "target_classic.nc"), target)
    group = zarr.open_group(os.path.join(out, "blocks.zarr"), mode="w", zarr_format=3)
    a = group.create_array("mcam_data", shape=blocks.shape, dtype="uint8",
                           chunks=(1, 1, 2, 100, 128))
    a[:] = blocks
    a2 = zarr.open_array(os.path.join(out, "target_v2.zarr"), mode="w", zarr_format=2,
                         shape=target.shape, dtype="uint8", chunks=(1, 2, 1, 384, 256))
    a2[:] = target
    with open(os.path.join(out, "instrument.toml"), "w") as f:
        f.write(f"""# The instrument of make_recording.py, as its user would describe it.
name = "pinhole test rig"
[grid]
rows = {ROWS}
cols = {COLS}
pitch_mm = {PITCH}
[optics]
focal_mm = {FOCAL}
working_distance_mm = {H_LENS:.4f}
[sensor]
pixel_pitch_um = {PIXEL * 1e3}
array = [{ARRAY[0]}, {ARRAY[1]}]
bayer = "{BAYER}"
[readout]
binning = {BINNING}
crop = {{ x = {CROP[0]}, y = {CROP[1]}, width = {CROP[2]}, height = {CROP[3]} }}
[tolerances]            # the rig's poses are drawn within these (wider than the MCAM's)
lens_xy_mm = 0.4
lens_z_mm = 0.5
rotation_deg = 0.5
[[camera]]
row = 0
col = 1
dx_mm = {round(POSES[1]["dx"], 2)}
""")
    with open(os.path.join(out, "truth.json"), "w") as f:
        json.dump({"poses": POSES, "blocks": BLOCKS, "base_rgb": BASE.tolist()}, f)
    return 0


if __name__ == "__main__":
    sys.exit(main())
