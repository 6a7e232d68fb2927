"""useq-schema acquisition plans: an ``MDASequence``'s time points and exposures as MCAM
acquisitions.

The MCAM has no stage and no focus drive: a sequence with positions, a grid or a z plan is
refused, naming the axis. The time plan sets the frame rate (its interval; ``0`` is as fast as
the mode allows) and the number of snapshots; each channel's ``exposure`` (ms) one acquisition
of every time point (the array cannot switch exposure between frames of a free-running video,
so channels come one after another, whatever the sequence's axis order). A channel without an
exposure keeps the mode's.
"""

from __future__ import annotations

import os
from typing import TYPE_CHECKING, Any

import xarray as xr

if TYPE_CHECKING:
    import useq

    from .instrument import Instrument


def _sequence(sequence: Any) -> useq.MDASequence:
    import useq

    if isinstance(sequence, useq.MDASequence):
        return sequence
    return useq.MDASequence.model_validate(sequence)


def mda_plan(sequence: Any, mode: str = "60fps") -> list[dict[str, Any]]:
    """The acquisitions an ``MDASequence`` (or its dict) asks of the MCAM in ``mode``: one
    per channel, each ``{"mode", "fps", "exposure_ms", "snapshots", "channel"}`` (``fps`` and
    ``exposure_ms`` ``None`` where the sequence leaves the mode's)."""
    seq = _sequence(sequence)
    sizes = {str(getattr(k, "value", k)): v for k, v in seq.sizes.items()}
    for axis, what in (("p", "stage positions"), ("g", "a grid plan"), ("z", "a z plan")):
        if sizes.get(axis, 0) > 0:
            raise ValueError(
                f"the sequence has {what}: the MCAM has no stage or focus drive (its 54 cameras "
                "image the whole field at once); drop that axis"
            )
    plan = seq.time_plan
    if plan is None:
        snapshots, fps = 1, None
    else:
        if hasattr(plan, "phases"):
            raise ValueError("a multi-phase time plan: give one interval and one count")
        snapshots = plan.num_timepoints()
        interval = plan.interval.total_seconds()
        if interval < 0:
            raise ValueError(f"the time plan's interval is negative ({interval} s)")
        fps = "max" if interval == 0 else 1.0 / interval
    if snapshots < 1:
        raise ValueError("the time plan has no time point")
    channels = list(seq.channels) or [None]
    steps = []
    for c in channels:
        if c is not None and getattr(c, "acquire_every", 1) != 1:
            raise ValueError(f"channel {c.config}: acquire_every is not supported (every frame is acquired)")
        steps.append(
            {
                "mode": mode,
                "fps": fps,
                "exposure_ms": None if c is None else c.exposure,
                "snapshots": snapshots,
                "channel": None if c is None else c.config,
            }
        )
    return steps


def acquire_mda(
    instrument: Instrument,
    sequence: Any,
    *,
    mode: str = "60fps",
    store: str | os.PathLike[str] | None = None,
    force: bool = False,
    **changes: Any,
) -> xr.Dataset:
    """Run an ``MDASequence`` on ``instrument`` in ``mode`` with ``changes`` (``crop``,
    ``downsample``, ``gain``, ...; see :func:`mda_plan`): each
    channel's acquisition applied and acquired in turn, into memory, or with ``store`` (one
    channel only) into a new store. The Datasets of several channels are joined along
    ``frame``, with the coordinate ``channel`` saying which each frame belongs to."""
    steps = mda_plan(sequence, mode)
    if store is not None and len(steps) > 1:
        raise ValueError(f"{len(steps)} channels need one store each: acquire them one by one, or into memory")
    parts = []
    for step in steps:
        asked = {k: step[k] for k in ("fps", "exposure_ms") if step[k] is not None}
        instrument.apply(step["mode"], **{**changes, **asked})
        ds = instrument.acquire(step["snapshots"], store, force=force)
        ds = ds.assign_coords(channel=("frame", [step["channel"] or ""] * ds.sizes["frame"]))
        parts.append(ds)
    if len(parts) == 1:
        return parts[0]
    return xr.concat(parts, dim="frame", combine_attrs="drop_conflicts")
