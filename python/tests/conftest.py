"""Shared recordings: a flat target and gauge blocks from the simulated 1x3 array at 230 fps,
and the target's calibration, made once per session through the package itself."""

from __future__ import annotations

from pathlib import Path
from typing import Any

import pytest

import mcam


@pytest.fixture(scope="session")
def recordings(tmp_path_factory: pytest.TempPathFactory) -> dict[str, Any]:
    d = tmp_path_factory.mktemp("recordings")
    paths = {"target": d / "target.zarr", "run": d / "run.zarr", "calibration": d / "calib.json"}
    for scene, key in [("calibration-target", "target"), ("gauge-blocks", "run")]:
        cam = mcam.Instrument(f"sim?cameras=1x3&scene={scene}")
        cam.apply("230fps")
        ds = cam.acquire(2, paths[key])
        assert ds.attrs["account"]["snapshots_complete"] == 2
    progress: list[tuple[str, int, int]] = []
    cal = mcam.calibrate(
        paths["target"], paths["calibration"], png=d / "figures", progress=lambda *a: progress.append(a)
    )
    return {**paths, "calibration_progress": progress, "residual_figure": cal["residual_figure"]}
