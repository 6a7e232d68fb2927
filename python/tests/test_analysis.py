"""Calibrate, reconstruct, open, evaluate from Python, against the simulator's ground truth."""

from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np
import pytest
import xarray as xr

import mcam


def test_reconstruct_opens_as_a_dataset_with_units_and_nan_where_unseen(
    recordings: dict[str, Any], tmp_path: Path
) -> None:
    seen: list[tuple[str, int, int]] = []
    report = mcam.reconstruct(
        recordings["run"],
        recordings["calibration"],
        tmp_path / "recon.zarr",
        method="direct",
        progress=lambda *a: seen.append(a),
    )
    assert report["frames"] == 2 and report["finished"]
    assert seen[-1] == ("frames", 2, 2)
    ds = mcam.open_recon(tmp_path / "recon.zarr")
    assert ds.height.dims == ("t", "y", "x") and ds.composite.dims == ("t", "c", "y", "x")
    assert ds.height.attrs["units"] == "mm" and ds.x.attrs["units"] == "mm"
    assert ds.t.attrs["units"] == "s"
    assert ds.composite.dtype == np.uint8
    assert ds.sizes["x"] == report["composite"][0] and ds.sizes["y"] == report["composite"][1]
    # The pixel pitch is the report's.
    np.testing.assert_allclose(np.diff(ds.x.values[:2]) * 1e3, report["pixel_um"], rtol=1e-6)
    h = ds.height.isel(t=0).values
    views = ds.views.values
    assert np.isnan(h[views < 2]).all()
    assert np.isfinite(h[views >= 2]).mean() > 0.5
    # The gauge blocks stand up to 1.4 mm on a 0 mm background.
    assert -0.2 < np.nanpercentile(h, 5) < 0.2 and 0.8 < np.nanpercentile(h, 99) < 1.6
    # The frame times are the run's: 230 fps.
    np.testing.assert_allclose(np.diff(ds.t.values), 1 / 230, rtol=0.02)


def test_evaluation_against_the_ground_truth(recordings: dict[str, Any], tmp_path: Path) -> None:
    out = tmp_path / "recon.zarr"
    mcam.reconstruct(recordings["run"], recordings["calibration"], out, method="direct", progress=False)
    e = mcam.evaluate(out, recordings["run"])
    f = e["frames"][0]
    # A height map of zeros scores over 500 um here; the direct method about 180.
    assert f["height_rmse_um"] < 300, f["height_rmse_um"]
    assert f["gauge"]["mean_accuracy_um"] < 100, f["gauge"]
    assert e["registration_rms_px"] < 1.0
    assert e["ground_truth"] is True and e["warnings"] == []


def test_evaluation_without_ground_truth(recordings: dict[str, Any], tmp_path: Path) -> None:
    """Real gauge blocks, as a lab evaluates them: at the layout's positions they score as
    against the simulator's truth; by nominal heights alone the close blocks are refused."""
    out = tmp_path / "recon.zarr"
    mcam.reconstruct(recordings["run"], recordings["calibration"], out, method="direct", progress=False)
    truth = mcam.evaluate(out, recordings["run"])
    layout = Path(__file__).resolve().parents[2] / "sensor-sim/scenes/gauge-blocks.layout.toml"
    e = mcam.evaluate(out, gauge_layout=layout, png=tmp_path / "figures")
    assert e["ground_truth"] is False and e["matched_by"] == "position"
    by_layout = {b["nominal_mm"]: b["accuracy_um"] for b in e["frames"][0]["gauge_blocks"]}
    by_truth = {b["nominal_mm"]: b["accuracy_um"] for b in truth["frames"][0]["gauge"]["gauge_blocks"]}
    assert by_layout.keys() == by_truth.keys() and len(by_layout) >= 4, (by_layout, by_truth)
    for h, a in by_layout.items():
        assert abs(a - by_truth[h]) < 0.5, (h, a, by_truth[h])
    assert e["mean_accuracy_um"] < 100
    png = Path(e["figure"])
    assert png == tmp_path / "figures/gauge-blocks.png" and png.read_bytes()[1:4] == b"PNG"
    # 1.00, 1.02 and 1.05 mm are closer than the map's spread: rank matching refuses.
    with pytest.raises(mcam.McamError, match="closer than their spread"):
        mcam.evaluate(out, gauge_heights=[1, 1.02, 1.05, 1.1, 1.2, 1.4])
    with pytest.raises(ValueError, match="--truth"):
        mcam.evaluate(out)
    with pytest.raises(ValueError, match="--speed"):
        mcam.evaluate(out, recordings["run"], speed=2)
    with pytest.raises(ValueError, match="--margin-mm"):
        mcam.evaluate(out, recordings["run"], margin_mm=-1)
    assert "--gauge-layout" in mcam.evaluate_help()


def test_reconstruct_takes_the_command_s_options(recordings: dict[str, Any], tmp_path: Path) -> None:
    help_text = mcam.reconstruct_help()
    for flag in ["--method", "--h-max", "--png", "--cmap", "--clim", "--format", "--steps", "--model"]:
        assert flag in help_text, flag
    with pytest.raises(ValueError, match="--method"):
        mcam.reconstruct(recordings["run"], recordings["calibration"], tmp_path / "r.zarr", method="magic")
    with pytest.raises(ValueError, match="--png"):
        mcam.reconstruct(recordings["run"], recordings["calibration"], tmp_path / "r.zarr", cmap="viridis")
    with pytest.raises(ValueError, match="--h-min"):
        mcam.reconstruct(
            recordings["run"], recordings["calibration"], tmp_path / "r.zarr", method="direct", h_min=2, h_max=1
        )
    assert not (tmp_path / "r.zarr").exists()
    # The plain layout and previews with a fixed colour range, as on the command line.
    report = mcam.reconstruct(
        recordings["run"],
        recordings["calibration"],
        tmp_path / "plain.zarr",
        method="direct",
        format="plain",
        png=tmp_path / "png",
        clim=(-0.2, 1.5),
        progress=False,
    )
    assert len(report["previews"]) >= 2
    plain = mcam.open_recon(tmp_path / "plain.zarr")
    ome = xr.open_zarr(tmp_path / "plain.zarr", zarr_format=3)
    assert plain.attrs["recon"]["format"].endswith("/1") and "height" in ome


def test_failures_name_their_cause(recordings: dict[str, Any], tmp_path: Path) -> None:
    with pytest.raises(mcam.McamError, match="nothing.zarr"):
        mcam.reconstruct(tmp_path / "nothing.zarr", recordings["calibration"], tmp_path / "o.zarr", method="direct")
    bad = tmp_path / "bad.json"
    bad.write_text("{}")
    with pytest.raises(mcam.McamError, match="calibration"):
        mcam.reconstruct(recordings["run"], bad, tmp_path / "o.zarr", method="direct")
    with pytest.raises(mcam.McamError, match="exists"):
        mcam.calibrate(recordings["target"], recordings["calibration"])


def test_calibration_reports_its_progress(recordings: dict[str, Any]) -> None:
    seen = recordings["calibration_progress"]
    assert seen[0][0] == "fitting" and seen[0][1] == 0
    total = seen[-1][2]
    assert total > 10 and seen[-1] == ("fitting", total, total)
    done = [d for _, d, _ in seen]
    assert done == sorted(done) and len(set(done)) == total + 1


def test_calibration_draws_its_residual_map(recordings: dict[str, Any]) -> None:
    figure = recordings["residual_figure"]
    path = Path(figure["path"])
    assert path.name == "residuals.png" and path.read_bytes()[1:4] == b"PNG"
    assert figure["cameras"] == 3
    rms, row, col = figure["worst"]
    # Grey levels of 255 in the overlaps: a fitted calibration leaves a few.
    assert 0 < rms < 20 and row == 0 and 0 <= col < 3, figure


def test_photometric_pass_reports_its_progress(recordings: dict[str, Any], tmp_path: Path) -> None:
    seen: list[tuple[str, int, int]] = []
    cal = mcam.calibrate(
        recordings["run"],
        tmp_path / "photometric.json",
        photometric_only=True,
        calibration=recordings["calibration"],
        progress=lambda *a: seen.append(a),
    )
    assert seen == [("background", 1, 2), ("background", 2, 2)]
    assert cal["photometric_pass"]["frames"] == 2
    with pytest.raises(ValueError, match="png"):
        mcam.calibrate(
            recordings["run"],
            tmp_path / "p2.json",
            photometric_only=True,
            calibration=recordings["calibration"],
            png=tmp_path / "figures",
        )
