"""useq-schema MDASequences as acquisition plans."""

from __future__ import annotations

import numpy as np
import pytest
import useq

import mcam


def test_time_points_and_exposures_become_acquisitions() -> None:
    seq = useq.MDASequence(
        time_plan={"interval": 0.02, "loops": 3},
        channels=[{"config": "bright", "exposure": 8.0}, {"config": "dim", "exposure": 4.0}],
    )
    steps = mcam.mda_plan(seq, mode="230fps")
    assert [s["exposure_ms"] for s in steps] == [8.0, 4.0]
    assert all(s["snapshots"] == 3 and abs(s["fps"] - 50.0) < 1e-9 for s in steps)
    cam = mcam.Instrument("sim?cameras=1x2&pixels=pattern")
    ds = mcam.acquire_mda(cam, seq, mode="230fps", crop="640x480")
    assert ds.sizes["frame"] == 6
    assert ds.channel.values.tolist() == ["bright"] * 3 + ["dim"] * 3
    np.testing.assert_allclose(ds.exposure_s.values[:3], 0.008, rtol=1e-3)
    np.testing.assert_allclose(ds.exposure_s.values[3:], 0.004, rtol=1e-3)
    # 50 frames per second, from the instrument's own clock.
    np.testing.assert_allclose(np.diff(ds.time_s.values[:3, 0, 0]), 0.02, rtol=1e-3)


def test_axes_the_mcam_does_not_have_are_refused() -> None:
    with pytest.raises(ValueError, match="z plan"):
        mcam.mda_plan({"z_plan": {"range": 2, "step": 1}})
    with pytest.raises(ValueError, match="stage positions"):
        mcam.mda_plan({"stage_positions": [(0, 0, 0), (1, 1, 0)]})
    steps = mcam.mda_plan({"time_plan": {"interval": 0, "loops": 2}})
    assert steps == [{"mode": "60fps", "fps": "max", "exposure_ms": None, "snapshots": 2, "channel": None}]
