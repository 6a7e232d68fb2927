"""An independent peer for the height reconstruction: OpenCV StereoSGBM on neighbouring cameras
rectified onto the focal plane with the TRUE camera maps, optionally refined to sub-pixel
disparity by 1D Lucas-Kanade, triangulated exactly per camera and placed at the true position.

Usage:
  peer_sgbm.py DIR --refine none|lk --out HEIGHTS.npy [--block-size N] [--interp linear|lanczos4]
  peer_sgbm.py --self-test [--block-size N]

Input, DIR (written by the Rust side):
- meta.json: {"canvas": {"x0": mm, "y0": mm, "pixel_mm": mm, "width": int, "height": int},
  "cameras": [{"index": i, "row": r, "col": c, "lens_mm": [x, y, z]}, ...],
  "h_min_mm": -0.4, "h_max_mm": 2.0}. Canvas pixel (i, j) (column, row) has its centre at
  object (x0 + (i + 0.5) pixel_mm, y0 + (j + 0.5) pixel_mm); lens z is the lens height above
  the focal plane (h = 0); object x runs along the camera rows.
- cam{i}_gray.npy: float (H, W), the grey image of camera i in 0..1 (all cameras equal H, W).
- cam{i}_map.npy: float (canvas height, canvas width, 2): for each canvas pixel centre on the
  focal plane, the image coordinates (u, v) where the true camera model images it, pixel
  centres at +0.5; NaN outside the frame. Cameras whose files are absent are skipped.
A missing DIR or meta.json, or a malformed file, is one line on stderr and exit code 2.

Output: HEIGHTS.npy, float32 (canvas height, canvas width), height in mm, NaN where no pair
gives an estimate; and one JSON line on stdout: {"method": "sgbm" | "sgbm+lk", "seconds"
(estimation wall time, file loading excluded), "pairs", "valid_fraction" (canvas pixels with a
height over those that both cameras of at least one pair see)}.

Method, for each pair of cameras (row r, col c) and (r, c + 1); left = the smaller lens x:
1. Rectify each camera onto the canvas with cv2.remap through its map (--interp: bilinear by
   default; lanczos4 halves the noise on fine speckle, see the self-test).
2. Normalise each view by a masked local high-pass: (I - local mean) / local std, Gaussian
   windows of sigma 3 and 6 px. Gain, offset and vignetting differences between views then do
   not bias the match. SGBM gets it as uint8 (128 + 32 n, clipped); LK the float image.
3. StereoSGBM (3-way mode, P1 = 8 bs^2, P2 = 32 bs^2, uniqueness 5, speckle window 100 and
   range 1, left-right check 1 px) over minDisparity..+numDisparities covering the
   disparities of h_min..h_max (computed per pair, exactly) with a 2 px margin. Results are
   kept only where both views are valid over the block and the disparity reach.
4. --refine lk: per left pixel x, Gauss-Newton on sum_w (L(x) - R(x - d, y - k d))^2 over a
   9 x 9 window, 5 iterations, k the (hundredths of a pixel) vertical drift of the match per
   pixel of disparity. R is warped by Lanczos-4 in x with exact float weights (its gradient
   from the kernel's derivative) and linearly in y: cv2.remap's 1/32 px map rounding and a
   short kernel's phase-dependent bias are each worth several um here. With r = L - R_w and
   g = dR_w/dx + k dR_w/dy: delta = -sum(g r) / sum(g g) with the window sums by cv2.boxFilter
   (each neighbour linearised to the centre's d), |delta| <= 0.5 px per iteration. Rejected:
   a refined disparity more than 1 px from SGBM's, window gradient energy under a tenth of the
   pair's median, or a window less than half valid.
5. Exact triangulation, unequal lens heights included: with q = P + (P - c) h / (c_z - h) for
   each camera, the left pixel q_a and the match q_b = q_a - (d pixel_mm, k d pixel_mm) give
   q_a - q_b = Dir h / (zb - h), Dir = c_b - (zb / za) c_a + q_a (zb / za - 1), so
   h = D zb / (D + Dir_x) with D = d pixel_mm, and P = (q_a (za - h) + c_a h) / za. Heights
   are splatted bilinearly at P and averaged over all pairs.

--self-test renders three cameras in a row (13.5 mm apart, lens heights differing by up to
0.55 mm, rolled, with radial distortion and unequal gains and vignetting) over a speckled
plane at h = 0 with a 4 mm block at 1.2 mm; it runs both methods with both interpolations and
fails unless sgbm+lk's block and background medians are within 20 um of the truth and LK cuts
the block's std to under 0.8 of plain SGBM's.
"""

import argparse
import json
import math
import os
import sys
import tempfile
import time

import cv2
import numpy as np

NORM_SIGMA_MEAN = 3.0  # px, local mean of the high-pass
NORM_SIGMA_STD = 6.0  # px, local contrast
NORM_SCALE = 32.0  # uint8 grey levels per local std for SGBM
DISP_MARGIN = 2  # px beyond the disparity that h_min..h_max needs
LK_WINDOW = 9
LK_ITERATIONS = 5
LK_TAPS = 4  # Lanczos-4 (8 taps) for the warp of R
LK_STEP = 0.5  # px, largest update per iteration
LK_MAX_MOVE = 1.0  # px from the SGBM disparity
LK_MIN_ENERGY = 0.1  # of the pair's median window gradient energy
SPLAT_MIN_WEIGHT = 0.25
INTERP = {"linear": cv2.INTER_LINEAR, "lanczos4": cv2.INTER_LANCZOS4}  # rectification


class InputError(Exception):
    """A problem with DIR: reported as one line, exit code 2."""


# ----------------------------------------------------------------------------- input


def load(directory):
    """meta (dict) and cameras: dicts with index, row, col, lens (3,), gray, map."""
    meta_path = os.path.join(directory, "meta.json")
    if not os.path.isdir(directory):
        raise InputError(f"{directory}: no such directory")
    if not os.path.isfile(meta_path):
        raise InputError(f"{meta_path}: missing")
    try:
        with open(meta_path) as f:
            meta = json.load(f)
        canvas = meta["canvas"]
        for key in ("x0", "y0", "pixel_mm"):
            canvas[key] = float(canvas[key])
        for key in ("width", "height"):
            canvas[key] = int(canvas[key])
        meta["h_min_mm"] = float(meta["h_min_mm"])
        meta["h_max_mm"] = float(meta["h_max_mm"])
        entries = [
            (int(c["index"]), int(c["row"]), int(c["col"]), [float(v) for v in c["lens_mm"]])
            for c in meta["cameras"]
        ]
    except (OSError, ValueError, KeyError, TypeError) as e:
        raise InputError(f"{meta_path}: malformed ({type(e).__name__}: {e})") from None
    if canvas["pixel_mm"] <= 0 or canvas["width"] <= 0 or canvas["height"] <= 0:
        raise InputError(f"{meta_path}: canvas needs positive pixel_mm, width, height")
    if not meta["h_min_mm"] < meta["h_max_mm"]:
        raise InputError(f"{meta_path}: h_min_mm must be below h_max_mm")
    map_shape = (canvas["height"], canvas["width"], 2)
    cameras, gray_shape = [], None
    for index, row, col, lens in entries:
        if len(lens) != 3 or not lens[2] > 0:
            raise InputError(f"{meta_path}: camera {index}: lens_mm must be [x, y, z > 0]")
        gray_path = os.path.join(directory, f"cam{index}_gray.npy")
        map_path = os.path.join(directory, f"cam{index}_map.npy")
        if not (os.path.isfile(gray_path) and os.path.isfile(map_path)):
            continue
        gray, cmap = load_array(gray_path), load_array(map_path)
        if gray.ndim != 2:
            raise InputError(f"{gray_path}: shape {gray.shape}, expected (H, W)")
        if not np.isfinite(gray).all():
            raise InputError(f"{gray_path}: holds NaN or infinite values")
        if gray_shape is None:
            gray_shape = gray.shape
        elif gray.shape != gray_shape:
            raise InputError(f"{gray_path}: shape {gray.shape}, other cameras {gray_shape}")
        if cmap.shape != map_shape:
            raise InputError(f"{map_path}: shape {cmap.shape}, expected {map_shape}")
        cameras.append(
            {
                "index": index,
                "row": row,
                "col": col,
                "lens": np.array(lens, dtype=np.float64),
                "gray": gray.astype(np.float32),
                "map": cmap.astype(np.float32),
            }
        )
    return meta, cameras


def load_array(path):
    try:
        a = np.load(path, allow_pickle=False)
    except (OSError, ValueError) as e:
        raise InputError(f"{path}: not a readable .npy array ({type(e).__name__})") from None
    if not np.issubdtype(a.dtype, np.floating):
        raise InputError(f"{path}: dtype {a.dtype}, expected float32")
    if not np.isfinite(a).any():
        raise InputError(f"{path}: no finite values")
    return a


# ------------------------------------------------------------------------- sampling


def lanczos_weights(t, a):
    """Weights, and their derivatives in t, of the taps k = 1 - a .. a for a sample at
    x0 + t (0 <= t < 1): Lanczos-a, normalised to sum 1."""
    ws, dws = [], []
    for k in range(1 - a, a + 1):
        s = t - k
        sinc, sinc_a = np.sinc(s), np.sinc(s / a)
        with np.errstate(invalid="ignore", divide="ignore"):
            dsinc = np.where(s == 0, 0, (np.cos(np.pi * s) - sinc) / s)
            dsinc_a = np.where(s == 0, 0, (np.cos(np.pi * s / a) - sinc_a) / s)
        ws.append(sinc * sinc_a)
        dws.append(dsinc * sinc_a + sinc * dsinc_a)
    total, dtotal = sum(ws), sum(dws)
    return [
        ((w / total).astype(np.float32), ((dw * total - w * dtotal) / total**2).astype(np.float32))
        for w, dw in zip(ws, dws)
    ]


def warp_x(img, fx, fy, taps):
    """img at (fx, fy) (array coordinates), interpolated in x by Lanczos-`taps` with exact
    float weights (gradient from the kernel's derivative) and linearly in y (the y shifts here
    are hundredths of a pixel). Returns value, d/dx, d/dy."""
    h, w = img.shape
    x0, y0 = np.floor(fx), np.floor(fy)
    tx, ty = fx - x0, (fy - y0).astype(np.float32)
    x0, y0 = x0.astype(np.int64), y0.astype(np.int64)
    ya, yb = np.clip(y0, 0, h - 1) * w, np.clip(y0 + 1, 0, h - 1) * w
    flat = img.ravel()
    va = vb = da = db = 0
    for k, (wk, dwk) in zip(range(1 - taps, taps + 1), lanczos_weights(tx, taps)):
        xk = np.clip(x0 + k, 0, w - 1)
        ra, rb = flat[ya + xk], flat[yb + xk]
        va, vb = va + wk * ra, vb + wk * rb
        da, db = da + dwk * ra, db + dwk * rb
    return (1 - ty) * va + ty * vb, (1 - ty) * da + ty * db, vb - va


# ----------------------------------------------------------------------- estimation


def rectify(cam, interp):
    """The camera's view on the canvas within the bounding box of its valid pixels:
    adds box (i0, j0, i1, j1), img, valid, norm (normalised high-pass) to cam."""
    m = cam["map"]
    hh, ww = cam["gray"].shape
    u, v = m[..., 0] - 0.5, m[..., 1] - 0.5  # array coordinates
    with np.errstate(invalid="ignore"):
        valid = (u >= -0.5) & (u <= ww - 0.5) & (v >= -0.5) & (v <= hh - 0.5)
    rows, cols = np.nonzero(valid.any(axis=1))[0], np.nonzero(valid.any(axis=0))[0]
    if rows.size == 0:
        cam["box"] = None
        return
    j0, j1, i0, i1 = rows[0], rows[-1] + 1, cols[0], cols[-1] + 1
    valid = valid[j0:j1, i0:i1]
    u = np.where(valid, u[j0:j1, i0:i1], -1).astype(np.float32)
    v = np.where(valid, v[j0:j1, i0:i1], -1).astype(np.float32)
    img = cv2.remap(cam["gray"], u, v, INTERP[interp], borderMode=cv2.BORDER_REPLICATE)
    img = np.where(valid, img, 0).astype(np.float32)
    cam.update(box=(i0, j0, i1, j1), img=img, valid=valid, norm=normalize(img, valid))


def normalize(img, valid):
    """Masked local high-pass over local contrast, zero outside valid."""
    m = valid.astype(np.float32)

    def mean(a, sigma):
        num = cv2.GaussianBlur(a * m, (0, 0), sigma)
        den = cv2.GaussianBlur(m, (0, 0), sigma)
        return num / np.maximum(den, 1e-3)

    hp = (img - mean(img, NORM_SIGMA_MEAN)) * m
    var = mean(hp * hp, NORM_SIGMA_STD)
    eps = 1e-4 * float(np.median(var[valid])) + 1e-12
    return np.where(valid, hp / np.sqrt(var + eps), 0).astype(np.float32)


def extract(cam, box):
    """cam's norm and valid over canvas box (i0, j0, i1, j1), zero / False outside its own."""
    i0, j0, i1, j1 = box
    norm = np.zeros((j1 - j0, i1 - i0), np.float32)
    valid = np.zeros(norm.shape, bool)
    a0, b0, a1, b1 = cam["box"]
    x0, y0, x1, y1 = max(i0, a0), max(j0, b0), min(i1, a1), min(j1, b1)
    if x0 < x1 and y0 < y1:
        dst = (slice(y0 - j0, y1 - j0), slice(x0 - i0, x1 - i0))
        src = (slice(y0 - b0, y1 - b0), slice(x0 - a0, x1 - a0))
        norm[dst] = cam["norm"][src]
        valid[dst] = cam["valid"][src]
    return norm, valid


def pair_heights(a, b, meta, block_size, refine):
    """Heights from the pair (a left, b right): (px, py, h), the true positions (mm) and heights
    of the left pixels with an estimate, and the pair's overlap (box, both-valid mask); None
    when the cameras do not overlap."""
    canvas = meta["canvas"]
    pix = canvas["pixel_mm"]
    (ai0, aj0, ai1, aj1), (bi0, bj0, bi1, bj1) = a["box"], b["box"]
    i0, j0, i1, j1 = max(ai0, bi0), max(aj0, bj0), min(ai1, bi1), min(aj1, bj1)
    if i0 >= i1 or j0 >= j1:
        return None
    margin = 24
    box = (
        max(i0 - margin, 0),
        max(j0 - margin, 0),
        min(i1 + margin, canvas["width"]),
        min(j1 + margin, canvas["height"]),
    )
    left, valid_l = extract(a, box)
    right, valid_r = extract(b, box)
    both = valid_l & valid_r
    if both.sum() < 100:
        return None
    hh, ww = left.shape
    qx = canvas["x0"] + (box[0] + np.arange(ww) + 0.5) * pix
    qy = canvas["y0"] + (box[1] + np.arange(hh) + 0.5) * pix
    qx, qy = np.meshgrid(qx, qy)
    ca, cb = a["lens"], b["lens"]
    za, zb = ca[2], cb[2]
    # q_a - q_b = dir * h / (zb - h), dir per left pixel (exact for unequal lens heights).
    dir_x = cb[0] - zb / za * ca[0] + qx * (zb / za - 1)
    dir_y = cb[1] - zb / za * ca[1] + qy * (zb / za - 1)
    if np.abs(dir_x[both]).min() < 1.0:
        print(
            f"warning: cameras {a['index']}, {b['index']}: no baseline in x; skipped",
            file=sys.stderr,
        )
        return None
    ky = (dir_y / dir_x).astype(np.float32)  # vertical match drift per unit disparity
    dx_in = dir_x[both]
    dmin = min(
        float((h * dx_in / (zb - h)).min()) / pix for h in (meta["h_min_mm"], meta["h_max_mm"])
    )
    dmax = max(
        float((h * dx_in / (zb - h)).max()) / pix for h in (meta["h_min_mm"], meta["h_max_mm"])
    )
    min_disp = math.floor(dmin) - DISP_MARGIN
    num_disp = 16 * math.ceil((math.ceil(dmax) + DISP_MARGIN - min_disp + 1) / 16)

    def to8(n):
        return np.clip(np.rint(128 + NORM_SCALE * n), 0, 255).astype(np.uint8)

    bs = block_size
    sgbm = cv2.StereoSGBM_create(
        minDisparity=min_disp,
        numDisparities=num_disp,
        blockSize=bs,
        P1=8 * bs * bs,
        P2=32 * bs * bs,
        disp12MaxDiff=1,
        preFilterCap=63,
        uniquenessRatio=5,
        speckleWindowSize=100,
        speckleRange=1,
        mode=cv2.STEREO_SGBM_MODE_SGBM_3WAY,
    )
    raw = sgbm.compute(to8(left), to8(right))
    disp = raw.astype(np.float32) / 16.0
    # Both views valid over the block window plus the disparities h_min..h_max can give.
    reach = bs // 2 + 1
    reach_x = reach + math.ceil(max(dmax, -dmin)) + 1
    kernel = np.ones((2 * reach + 1, 2 * reach_x + 1), np.uint8)
    inner = cv2.erode(both.astype(np.uint8), kernel, borderValue=0).astype(bool)
    ok = inner & (raw >= min_disp * 16) & (disp >= dmin - 0.5) & (disp <= dmax + 0.5)
    if refine == "lk" and ok.any():
        disp, ok = lk_refine(left, right, both, disp, ok, ky)
    # Exact triangulation and the true position of the point.
    dd = disp[ok].astype(np.float64) * pix
    h = dd * zb / (dd + dir_x[ok])
    px = (qx[ok] * (za - h) + ca[0] * h) / za
    py = (qy[ok] * (za - h) + ca[1] * h) / za
    return (px, py, h), (box, both)


def lk_refine(left, right, valid, d0, ok, ky):
    """Iterative 1D Lucas-Kanade from the SGBM disparity d0: minimise, per left pixel x,
    sum_w (L(x) - R(x - d, y - ky d))^2 over the window. Returns the refined disparity and the
    kept mask."""
    hh, ww = left.shape
    ys, xs = np.mgrid[0:hh, 0:ww].astype(np.float64)
    weight = (ok & valid).astype(np.float32)
    d = np.where(ok, d0, np.median(d0[ok])).astype(np.float32)
    win = (LK_WINDOW, LK_WINDOW)

    def box(a):
        return cv2.boxFilter(a, -1, win, normalize=False, borderType=cv2.BORDER_CONSTANT)

    for _ in range(LK_ITERATIONS):
        rw, rx, ry = warp_x(right, xs - d, ys - ky * d, LK_TAPS)
        r = left - rw
        g = (rx + ky * ry) * weight  # d r / d d
        # r(d + delta) ~ r + g delta. The window of pixel x is warped by x's own d: a
        # neighbour y, warped by d_y, has r_y(d_x) ~ r_y + g_y (d_x - d_y), so the minimum is
        # at delta = -sum_w g r(d_x) / sum_w g g = -(sum g r + d_x sum g g - sum g g d) / sum g g.
        gg = g * g
        sgr, sgg, sggd = box(g * r), box(gg), box(gg * d)
        delta = -(sgr + d * sgg - sggd) / np.maximum(sgg, 1e-12)
        d = d + np.clip(delta, -LK_STEP, LK_STEP)
    count = box(weight)
    energy = sgg / np.maximum(count, 1)
    keep = ok & (count >= 0.5 * LK_WINDOW**2) & (np.abs(d - d0) <= LK_MAX_MOVE)
    if keep.any():
        keep &= energy >= LK_MIN_ENERGY * float(np.median(energy[keep]))
    return d, keep


def estimate(meta, cameras, block_size=7, refine="none", interp="linear"):
    """Heights on the canvas (float32, NaN where no pair sees), pair count, valid fraction."""
    canvas = meta["canvas"]
    cw, ch, pix = canvas["width"], canvas["height"], canvas["pixel_mm"]
    for cam in cameras:
        rectify(cam, interp)
    by_pos = {(c["row"], c["col"]): c for c in cameras if c["box"] is not None}
    acc = np.zeros(cw * ch)
    wsum = np.zeros(cw * ch)
    seen = np.zeros((ch, cw), bool)
    pairs = 0
    for (row, col), ca in sorted(by_pos.items()):
        cb = by_pos.get((row, col + 1))
        if cb is None:
            continue
        a, b = (ca, cb) if ca["lens"][0] <= cb["lens"][0] else (cb, ca)
        result = pair_heights(a, b, meta, block_size, refine)
        if result is None:
            continue
        pairs += 1
        (px, py, h), ((i0, j0, i1, j1), both) = result
        seen[j0:j1, i0:i1] |= both
        # Bilinear splat at the true position.
        fx = (px - canvas["x0"]) / pix - 0.5
        fy = (py - canvas["y0"]) / pix - 0.5
        x0, y0 = np.floor(fx).astype(np.int64), np.floor(fy).astype(np.int64)
        tx, ty = fx - x0, fy - y0
        for ox, oy, w in (
            (0, 0, (1 - tx) * (1 - ty)),
            (1, 0, tx * (1 - ty)),
            (0, 1, (1 - tx) * ty),
            (1, 1, tx * ty),
        ):
            xi, yi = x0 + ox, y0 + oy
            inside = (xi >= 0) & (xi < cw) & (yi >= 0) & (yi < ch)
            idx = yi[inside] * cw + xi[inside]
            acc += np.bincount(idx, w[inside] * h[inside], minlength=cw * ch)
            wsum += np.bincount(idx, w[inside], minlength=cw * ch)
    with np.errstate(invalid="ignore", divide="ignore"):
        heights = np.where(wsum >= SPLAT_MIN_WEIGHT, acc / wsum, np.nan)
    heights = heights.reshape(ch, cw).astype(np.float32)
    n_seen = int(seen.sum())
    fraction = float(np.isfinite(heights)[seen].sum() / n_seen) if n_seen else 0.0
    return heights, pairs, fraction


def run(directory, refine, out, block_size, interp="linear"):
    meta, cameras = load(directory)
    start = time.perf_counter()
    heights, pairs, fraction = estimate(meta, cameras, block_size, refine, interp)
    seconds = time.perf_counter() - start
    if pairs == 0:
        print("warning: no overlapping horizontal camera pair; all heights NaN", file=sys.stderr)
    np.save(out, heights)
    report = {
        "method": "sgbm+lk" if refine == "lk" else "sgbm",
        "seconds": round(seconds, 3),
        "pairs": pairs,
        "valid_fraction": round(fraction, 4),
    }
    print(json.dumps(report))
    return report


# ------------------------------------------------------------------------ self-test

ST_PIXEL = 0.0384  # mm, canvas pixel
ST_FRAME = (1040, 320)  # camera W, H: ~66 % overlap at 13.5 mm pitch
ST_LENS_Z = 26.23 * (1 + 9.6 / 1.1)  # f (1 + 1/M)
# (x, y, z offset, roll in degrees, radial distortion per mm^2, object pixel mm)
ST_CAMERAS = [
    (-13.5 + 0.04, 0.12, 0.0, 0.3, 1.0e-5, 0.0382),
    (0.0 - 0.03, -0.15, 0.25, -0.5, 1.2e-5, 0.0385),
    (13.5 + 0.02, 0.05, -0.3, 0.2, 0.8e-5, 0.0384),
]
ST_BLOCK = (0.4, 0.2, 4.0, 1.2)  # centre x, y, side, height (mm)
ST_CANVAS = (-34.0, -6.0, 68.0, 12.0)  # x0, y0, width, height (mm)


def bilinear(img, fx, fy):
    """img sampled at array coordinates (fx, fy) (0 = first pixel centre), exact weights,
    edges clamped."""
    h, w = img.shape
    x0, y0 = np.floor(fx), np.floor(fy)
    tx, ty = (fx - x0).astype(np.float32), (fy - y0).astype(np.float32)
    x0, y0 = x0.astype(np.int64), y0.astype(np.int64)
    xa, xb = np.clip(x0, 0, w - 1), np.clip(x0 + 1, 0, w - 1)
    ya, yb = np.clip(y0, 0, h - 1) * w, np.clip(y0 + 1, 0, h - 1) * w
    flat = img.ravel()
    top = flat[ya + xa] * (1 - tx) + flat[ya + xb] * tx
    bottom = flat[yb + xa] * (1 - tx) + flat[yb + xb] * tx
    return top * (1 - ty) + bottom * ty


class Texture:
    """Random speckle on a surface: value noise in three octaves (lattices of 0.077, 0.15 and
    0.31 mm, cubic interpolated), blurred by the optics (Gaussian, sigma 0.6 px) and one pixel's
    box, rasterised at a quarter pixel and read bilinearly (so a camera pixel is one sample)."""

    SUB = 4  # raster samples per pixel

    def __init__(self, rng, x0, y0, x1, y1):
        self.step = ST_PIXEL / self.SUB
        self.x0, self.y0 = x0, y0
        nx, ny = int((x1 - x0) / self.step) + 1, int((y1 - y0) / self.step) + 1
        total = np.zeros((ny, nx), np.float32)
        for factor, amp in ((8, 1.0), (16, 0.6), (32, 0.35)):
            lat = rng.standard_normal((ny // factor + 2, nx // factor + 2)).astype(np.float32)
            size = (lat.shape[1] * factor, lat.shape[0] * factor)
            total += amp * cv2.resize(lat, size, interpolation=cv2.INTER_CUBIC)[:ny, :nx]
        total = cv2.GaussianBlur(total, (0, 0), 0.6 * self.SUB)
        pixel_box = np.array([0.5] + [1.0] * (self.SUB - 1) + [0.5], np.float32) / self.SUB
        self.raster = cv2.sepFilter2D(total, -1, pixel_box, pixel_box)

    def __call__(self, x, y):
        return bilinear(self.raster, (x - self.x0) / self.step, (y - self.y0) / self.step)


def st_camera_model(spec):
    x, y, dz, roll, k, p = spec
    return {"c": np.array([x, y, ST_LENS_Z + dz]), "roll": np.deg2rad(roll), "k": k, "p": p}


def st_forward(model, qx, qy):
    """Focal-plane point -> image coordinates (pixel centres at +0.5)."""
    w, h = ST_FRAME
    cr, sr = np.cos(model["roll"]), np.sin(model["roll"])
    dx, dy = qx - model["c"][0], qy - model["c"][1]
    mx, my = cr * dx + sr * dy, -sr * dx + cr * dy
    f = 1 + model["k"] * (mx * mx + my * my)
    return w / 2 + mx * f / model["p"], h / 2 + my * f / model["p"]


def st_inverse(model, u, v):
    """Image coordinates -> focal-plane point (the inverse of st_forward)."""
    w, h = ST_FRAME
    mdx, mdy = (u - w / 2) * model["p"], (v - h / 2) * model["p"]
    mx, my = mdx, mdy
    for _ in range(8):
        f = 1 + model["k"] * (mx * mx + my * my)
        mx, my = mdx / f, mdy / f
    cr, sr = np.cos(model["roll"]), np.sin(model["roll"])
    return model["c"][0] + cr * mx - sr * my, model["c"][1] + sr * mx + cr * my


def st_render(model, ground, top_tex, rng, gain, offset):
    """The camera's grey image; the block hides the ground."""
    w, h = ST_FRAME
    u, v = np.meshgrid(np.arange(w) + 0.5, np.arange(h) + 0.5)
    qx, qy = st_inverse(model, u, v)
    cx, cy, cz = model["c"]
    bx, by, side, bh = ST_BLOCK
    # Where the ray through q is at the block's top: q + (c - q) bh / cz.
    tx, ty = qx + (cx - qx) * bh / cz, qy + (cy - qy) * bh / cz

    def in_block(x, y):
        return (np.abs(x - bx) <= side / 2) & (np.abs(y - by) <= side / 2)

    top = in_block(tx, ty)
    wall = ~top & in_block(qx, qy)  # passes the top's edge, meets a side wall
    value = ground(qx, qy)
    value[top] = top_tex(tx[top], ty[top])
    value[wall] *= 0.3
    value = 0.5 + 0.2 * value / ground.raster.std()
    uu, vv = (u - w / 2) / w, (v - h / 2) / w
    vignette = 1 - 0.5 * (uu * uu + vv * vv)
    img = gain * value * vignette + offset + rng.normal(0, 0.005, value.shape)
    return np.clip(img, 0, 1).astype(np.float32)


def st_write(directory, seed=3):
    rng = np.random.default_rng(seed)
    x0, y0, cw_mm, ch_mm = ST_CANVAS
    cw, ch = int(round(cw_mm / ST_PIXEL)), int(round(ch_mm / ST_PIXEL))
    ground = Texture(rng, x0 - 3, y0 - 3, x0 + cw_mm + 3, y0 + ch_mm + 3)
    bx, by, side, _ = ST_BLOCK
    top_tex = Texture(rng, bx - side, by - side, bx + side, by + side)
    qx = x0 + (np.arange(cw) + 0.5) * ST_PIXEL
    qy = y0 + (np.arange(ch) + 0.5) * ST_PIXEL
    qx, qy = np.meshgrid(qx, qy)
    cams = []
    for i, spec in enumerate(ST_CAMERAS):
        model = st_camera_model(spec)
        u, v = st_forward(model, qx, qy)
        outside = (u < 0) | (u > ST_FRAME[0]) | (v < 0) | (v > ST_FRAME[1])
        cmap = np.stack([np.where(outside, np.nan, u), np.where(outside, np.nan, v)], axis=-1)
        gain, offset = (1.0, 0.85, 1.1)[i], (0.0, 0.03, -0.02)[i]
        gray = st_render(model, ground, top_tex, rng, gain, offset)
        np.save(os.path.join(directory, f"cam{i}_gray.npy"), gray)
        np.save(os.path.join(directory, f"cam{i}_map.npy"), cmap.astype(np.float32))
        cams.append({"index": i, "row": 0, "col": i, "lens_mm": model["c"].tolist()})
    meta = {
        "canvas": {"x0": x0, "y0": y0, "pixel_mm": ST_PIXEL, "width": cw, "height": ch},
        "cameras": cams,
        "h_min_mm": -0.4,
        "h_max_mm": 2.0,
    }
    with open(os.path.join(directory, "meta.json"), "w") as f:
        json.dump(meta, f)
    return meta


def self_test(block_size):
    """Both methods, both rectification interpolations, on synthetic data of known heights."""
    failures = []
    with tempfile.TemporaryDirectory() as directory:
        t0 = time.perf_counter()
        meta = st_write(directory)
        print(f"self-test: synthetic data written in {time.perf_counter() - t0:.1f} s")
        c = meta["canvas"]
        x = c["x0"] + (np.arange(c["width"]) + 0.5) * c["pixel_mm"]
        y = c["y0"] + (np.arange(c["height"]) + 0.5) * c["pixel_mm"]
        x, y = np.meshgrid(x, y)
        bx, by, side, bh = ST_BLOCK
        dist = np.maximum(np.abs(x - bx), np.abs(y - by)) - side / 2  # > 0 outside the block
        # Away from the edges (windows, occlusion): 0.3 mm inside, 0.5 mm outside.
        seen = [
            np.isfinite(np.load(os.path.join(directory, f"cam{i}_map.npy"))[..., 0])
            for i in range(len(ST_CAMERAS))
        ]
        seen = np.logical_or.reduce([a & b for a, b in zip(seen, seen[1:])])
        regions = {"block": (dist < -0.3, bh), "background": (dist > 0.5, 0.0)}
        regions = {k: (m & seen, t) for k, (m, t) in regions.items()}
        for interp in INTERP:
            results = {}
            for refine in ("none", "lk"):
                out = os.path.join(directory, f"heights_{refine}_{interp}.npy")
                report = run(directory, refine, out, block_size, interp)
                heights = np.load(out)
                stats = {}
                for name, (mask, truth) in regions.items():
                    values = heights[mask & np.isfinite(heights)]
                    med = float(np.median(values))
                    mad = float(np.median(np.abs(values - med))) * 1.4826
                    stats[name] = {
                        "bias_um": round((med - truth) * 1e3, 2),
                        "std_um": round(float(values.std()) * 1e3, 2),
                        "robust_std_um": round(mad * 1e3, 2),
                        "coverage": round(values.size / int(mask.sum()), 4),
                    }
                results[report["method"]] = stats
                print(f"self-test {report['method']} ({interp}): {json.dumps(stats)}")
            lk, plain = results["sgbm+lk"], results["sgbm"]
            for name in regions:
                if abs(lk[name]["bias_um"]) > 20:
                    failures.append(
                        f"{interp}: sgbm+lk {name} median off by {lk[name]['bias_um']} um (> 20)"
                    )
            if not lk["block"]["std_um"] < 0.8 * plain["block"]["std_um"]:
                failures.append(f"{interp}: LK did not reduce the block's std (check the warp)")
    for f in failures:
        print(f"self-test failed: {f}")
    print("self-test: " + ("FAILED" if failures else "ok"))
    return 1 if failures else 0


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("dir", nargs="?", help="input directory (meta.json, cam*_gray/map.npy)")
    parser.add_argument("--refine", choices=("none", "lk"), default="none")
    parser.add_argument("--out", help="output heights .npy (float32, mm)")
    parser.add_argument("--block-size", type=int, default=7, help="SGBM block size (odd)")
    parser.add_argument(
        "--interp", choices=tuple(INTERP), default="linear", help="rectification interpolation"
    )
    parser.add_argument("--self-test", action="store_true")
    args = parser.parse_args()
    if args.block_size < 3 or args.block_size % 2 == 0:
        print("error: --block-size must be odd and at least 3", file=sys.stderr)
        return 2
    if args.self_test:
        return self_test(args.block_size)
    if not args.dir or not args.out:
        print("error: DIR and --out are required (or --self-test)", file=sys.stderr)
        return 2
    try:
        run(args.dir, args.refine, args.out, args.block_size, args.interp)
    except InputError as e:
        print(f"error: {e}", file=sys.stderr)
        return 2
    return 0


if __name__ == "__main__":
    sys.exit(main())
