"""Tracking from Python: simulated larvae acquired, reconstructed, tracked with a video, and
scored against the simulator's organisms, with the command's options and errors."""

from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np
import pytest

import mcam


def test_track_follows_the_simulated_larvae(recordings: dict[str, Any], tmp_path: Path) -> None:
    cam = mcam.Instrument("sim?cameras=1x3&scene=zebrafish-tracking")
    cam.apply("230fps", fps=20)
    run = tmp_path / "fish.zarr"
    ds = cam.acquire(4, run)
    assert ds.attrs["account"]["snapshots_complete"] == 4
    recon = tmp_path / "fish-recon.zarr"
    mcam.reconstruct(run, recordings["calibration"], recon, method="direct", progress=False)
    out = tmp_path / "tracks"
    video = tmp_path / "tracks.png"
    s = mcam.track(recon, out, video=video, video_fps=5, video_width=400)
    assert s["snapshots"] == 4 and s["tracks"] >= 1, s
    assert s["video"]["frames"] == 4 and s["video"]["size"][0] <= 400, s["video"]
    data = video.read_bytes()
    actl = data.index(b"acTL")
    assert int.from_bytes(data[actl + 4 : actl + 8], "big") == 4
    for name in ["tracks.csv", "tracks.parquet", "detections.csv", "summary.json"]:
        assert (out / name).is_file(), name
    table = np.genfromtxt(out / "tracks.csv", delimiter=",", names=True)
    assert set(np.unique(table["frame"]).astype(int)) <= {0, 1, 2, 3}
    # Heads stand 0.4 to 1.3 mm up (a row without a height: a head where one camera sees).
    heads = table["head_height_mm"][np.isfinite(table["head_height_mm"])]
    assert len(heads) >= len(table) / 2 and ((heads > 0.2) & (heads < 1.6)).all(), heads
    scores = mcam.evaluate(out, run)
    assert scores["recall"] >= 0.9 and scores["precision"] >= 0.9, scores
    # Two composite pixels are 77 um.
    assert scores["position_um"]["median_abs"] < 77, scores["position_um"]
    # A folder is not overwritten without force; bad options name the option.
    with pytest.raises(ValueError, match="force"):
        mcam.track(recon, out)
    with pytest.raises(ValueError, match="--kind"):
        mcam.track(recon, tmp_path / "t2", kind="whale")
    with pytest.raises(ValueError, match="--video"):
        mcam.track(recon, tmp_path / "t3", video=tmp_path / "v.avi")
    # False for an option the command does not have is refused too, never ignored.
    with pytest.raises(ValueError, match="--figures"):
        mcam.track(recon, tmp_path / "t4", figures=False)
    assert not any((tmp_path / t).exists() for t in ["t2", "t3", "t4"])
    assert "--max-gap" in mcam.track_help()
