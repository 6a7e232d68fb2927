"""An open MCAM: the native handle with acquisitions that come back as xarray Datasets."""

from __future__ import annotations

import os
from typing import Any

import xarray as xr

from . import _mcam
from .data import open_run, run_dataset


class Instrument:
    """An open MCAM (or its simulator).

    ``Instrument("sim")`` opens the simulated 9x6 array, ``Instrument("sim:3x2")`` a smaller
    one; ``unix:PATH``, ``serial:DEVICE`` and ``usb:BUS:ADDR`` real ones (the addresses of
    ``mcam --connect``).
    """

    def __init__(self, address: str = "sim") -> None:
        self._native = _mcam.Instrument(address)

    @property
    def address(self) -> str:
        """The address it was opened with."""
        return self._native.address

    @property
    def grid(self) -> tuple[int, int]:
        """The camera grid, (rows, columns)."""
        return self._native.grid

    @property
    def present(self) -> list[int]:
        """The cameras present, by index (row by row)."""
        return self._native.present

    @property
    def applied(self) -> dict[str, Any] | None:
        """The plan applied last (``None`` before :meth:`apply`)."""
        return self._native.applied

    def identify(self) -> dict[str, Any]:
        """The sensors' identity and the firmware's version."""
        return self._native.identify()

    def plan(self, mode: str | None = None, **changes: Any) -> dict[str, Any]:
        """The plan of ``mode`` (a preset of :func:`mcam.modes`) with ``changes`` (``crop``,
        ``downsample``, ``fps``, ``exposure_ms``, ``overlap``, ``gain``) for this instrument;
        nothing is applied."""
        return self._native.plan(mode, **changes)

    def apply(self, mode: str | None = None, **changes: Any) -> dict[str, Any]:
        """Plan ``mode`` with ``changes`` for this instrument and apply it (every sensor's
        registers written); returns the plan. ``fps="max"`` and ``exposure_ms="auto"`` ask
        for the fastest rate and the longest exposure the rolling-shutter overlap allows."""
        return self._native.apply(mode, **changes)

    def set_exposure_ms(self, ms: float) -> dict[str, Any]:
        """Change the applied mode's exposure; returns the plan."""
        return self._native.set_exposure_ms(ms)

    def set_gain(self, gain: float) -> dict[str, Any]:
        """Change the applied mode's analogue gain; returns the plan."""
        return self._native.set_gain(gain)

    def set_exposure_and_gain(self, ms: float, gain: float) -> dict[str, Any]:
        """Change both, landing in the same frame; returns the plan."""
        return self._native.set_exposure_and_gain(ms, gain)

    def counters(self) -> dict[str, int]:
        """The firmware's counters (packets and bytes sent, rows dropped, FIFO overflows,
        I2C and CRC errors)."""
        return self._native.counters()

    def read_register(self, name: str) -> dict[int, int]:
        """A CCS register by name from every present sensor, as {camera: value}."""
        return self._native.read_register(name)

    def acquire(
        self,
        snapshots: int,
        store: str | os.PathLike[str] | None = None,
        *,
        force: bool = False,
        compress: str = "none",
        max_bytes: int = 8 << 30,
    ) -> xr.Dataset:
        """Acquire ``snapshots`` snapshots in the applied mode.

        With ``store``, into a new Zarr store there (``force`` replaces one), returned opened
        (lazily) as :func:`mcam.open_run` opens it (``compress``: ``"none"``, ``"zstd"`` or
        ``"zstd:LEVEL"`` for its raw frames); without, into memory (refused above
        ``max_bytes`` of pixels). Either way a Dataset with ``raw`` (uint8, ``frame, image_y,
        image_x, y, x``), ``complete``, ``timestamp_cycles``, ``exposure_s``,
        ``analogue_gain`` and the coordinate ``time_s`` (each camera frame's start, seconds
        from the first); ``attrs["account"]`` is the acquisition's account (complete and
        dropped frames, start skew, warnings) and ``attrs["plan"]`` the mode.
        """
        if store is not None:
            account = self._native.acquire(snapshots, os.fspath(store), force=force, compress=compress)
            ds = open_run(store)
            ds.attrs["account"] = account
            return ds
        arrays = self._native.acquire_arrays(snapshots, max_bytes=max_bytes)
        return run_dataset(arrays)

    def __repr__(self) -> str:
        return repr(self._native)
