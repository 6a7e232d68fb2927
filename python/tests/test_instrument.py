"""The instrument from Python: plans, modes applied, acquisitions into memory and into stores,
and errors that name what is wrong."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest
import zarr

import mcam

PATTERN = "sim?cameras=2x3&pixels=pattern"


def test_presets_plan_as_the_paper_s_table() -> None:
    assert mcam.modes() == ["15fps", "60fps", "230fps", "full"]
    for name, fps, downsample in [("15fps", 15, 1), ("60fps", 60, 2), ("230fps", 230, 4)]:
        p = mcam.plan(name)
        assert p["name"] == name and p["downsample"] == downsample
        assert abs(p["fps"] - fps) < 0.5, p["fps"]
        assert p["grid"] == [9, 6] or tuple(p["grid"]) == (9, 6)
    changed = mcam.plan("60fps", exposure_ms=6)
    assert changed["name"] == "60fps+custom"
    assert abs(changed["exposure_s"] - 0.006) < 1e-4


def test_bad_options_raise_value_errors_naming_them() -> None:
    with pytest.raises(ValueError, match="speed"):
        mcam.plan("60fps", speed=2)
    with pytest.raises(ValueError, match="99fps"):
        mcam.plan("99fps")
    with pytest.raises(ValueError, match="fps"):
        mcam.plan("60fps", fps="fast")
    # The rolling-shutter calculation refuses an exposure too short for the overlap.
    with pytest.raises(ValueError, match="overlap"):
        mcam.plan("60fps", exposure_ms=1)
    with pytest.raises(mcam.McamError, match="address"):
        mcam.Instrument("nowhere:at-all")
    cam = mcam.Instrument(PATTERN)
    with pytest.raises(ValueError, match="apply"):
        cam.acquire(1)
    with pytest.raises(ValueError, match="register"):
        cam.read_register("no_such_register")


def test_memory_and_store_hold_the_same_pixels(tmp_path: Path) -> None:
    """The simulator's test pattern is the same for the same frame: an acquisition into
    memory and one into a store (read back by zarr-python, not by this package) agree pixel
    for pixel, camera for camera."""
    a = mcam.Instrument(PATTERN)
    a.apply("230fps", crop="640x480")
    mem = a.acquire(3)
    b = mcam.Instrument(PATTERN)
    b.apply("230fps", crop="640x480")
    stored = b.acquire(3, tmp_path / "run.zarr", compress="zstd")
    raw = zarr.open_group(str(tmp_path / "run.zarr"), mode="r")["raw"][...]
    assert mem.raw.shape == raw.shape == (3, 2, 3, 120, 160)
    assert mem.raw.dtype == np.uint8
    np.testing.assert_array_equal(mem.raw.values, raw)
    np.testing.assert_array_equal(stored.raw.values, raw)
    # Cameras differ from one another: a layout that put one camera everywhere would fail.
    assert not np.array_equal(raw[0, 0, 0], raw[0, 1, 2])
    assert bool(mem.complete.all()) and bool(stored.complete.all())
    assert mem.frame_id.values.tolist() == [0, 1, 2]


def test_times_are_the_instrument_s_clock(tmp_path: Path) -> None:
    """time_s comes from the FPGA's frame-start counter: consecutive snapshots are one
    frame period of the plan apart, the cameras of one snapshot within the start skew."""
    cam = mcam.Instrument(PATTERN)
    plan = cam.apply("230fps", crop="640x480", fps=100)
    ds = cam.acquire(4)
    t = ds.time_s.values
    period = np.diff(t[:, 0, 0])
    np.testing.assert_allclose(period, 1.0 / plan["fps"], rtol=1e-3)
    spread = (t.max(axis=(1, 2)) - t.min(axis=(1, 2))).max()
    assert spread < 1e-4, spread
    assert ds.time_s.attrs["units"] == "s"
    np.testing.assert_allclose(ds.exposure_s.values, plan["exposure_s"], rtol=1e-6)


def test_exposure_and_gain_changes_reach_the_frames() -> None:
    cam = mcam.Instrument(PATTERN)
    cam.apply("230fps", crop="640x480", fps=100)
    cam.set_exposure_and_gain(8.0, 2.0)
    ds = cam.acquire(2)
    np.testing.assert_allclose(ds.exposure_s.values, 0.008, rtol=1e-3)
    np.testing.assert_allclose(ds.analogue_gain.values, 2.0, rtol=1e-2)
    lines = cam.read_register("coarse_integration_time")
    assert len(lines) == 6 and len(set(lines.values())) == 1


def test_a_store_is_not_overwritten_without_force(tmp_path: Path) -> None:
    cam = mcam.Instrument(PATTERN)
    cam.apply("230fps", crop="640x480")
    cam.acquire(1, tmp_path / "run.zarr")
    before = json.loads((tmp_path / "run.zarr" / "zarr.json").read_text())
    with pytest.raises(mcam.McamError, match="exists"):
        cam.acquire(2, tmp_path / "run.zarr")
    after = json.loads((tmp_path / "run.zarr" / "zarr.json").read_text())
    assert before == after
    again = cam.acquire(2, tmp_path / "run.zarr", force=True)
    assert again.sizes["frame"] == 2


def test_memory_acquisitions_are_bounded() -> None:
    cam = mcam.Instrument(PATTERN)
    cam.apply("230fps", crop="640x480")
    with pytest.raises(ValueError, match="store"):
        cam.acquire(100, max_bytes=1_000_000)


def test_counters_and_identity() -> None:
    cam = mcam.Instrument(PATTERN)
    cam.apply("230fps", crop="640x480")
    cam.acquire(2)
    c = cam.counters()
    assert c["packets_sent"] > 0 and c["crc_errors"] == 0
    ident = cam.identify()
    assert ident and cam.grid == (2, 3) and cam.present == list(range(6))
