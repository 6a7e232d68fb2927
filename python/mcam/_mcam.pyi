"""Type hints of the extension module (python/src)."""

from collections.abc import Callable
from typing import Any

import numpy as np
import numpy.typing as npt

__version__: str

class McamError(Exception):
    """An MCAM operation failed; the message names what failed and why."""

def modes() -> list[str]: ...
def plan(mode: str | None = None, **changes: Any) -> dict[str, Any]: ...

class Instrument:
    def __init__(self, address: str = "sim") -> None: ...
    @property
    def address(self) -> str: ...
    @property
    def grid(self) -> tuple[int, int]: ...
    @property
    def present(self) -> list[int]: ...
    @property
    def applied(self) -> dict[str, Any] | None: ...
    def identify(self) -> dict[str, Any]: ...
    def plan(self, mode: str | None = None, **changes: Any) -> dict[str, Any]: ...
    def apply(self, mode: str | None = None, **changes: Any) -> dict[str, Any]: ...
    def set_exposure_ms(self, ms: float) -> dict[str, Any]: ...
    def set_gain(self, gain: float) -> dict[str, Any]: ...
    def set_exposure_and_gain(self, ms: float, gain: float) -> dict[str, Any]: ...
    def counters(self) -> dict[str, int]: ...
    def read_register(self, name: str) -> dict[int, int]: ...
    def acquire(
        self, snapshots: int, store: str, *, force: bool = False, compress: str = "none"
    ) -> dict[str, Any]: ...
    def acquire_arrays(
        self, snapshots: int, *, max_bytes: int = ...
    ) -> dict[str, npt.NDArray[np.generic] | dict[str, Any] | float]: ...

def calibrate(
    target: str,
    out: str,
    *,
    frame: int | None = None,
    raised: str | None = None,
    raised_mm: float | None = None,
    photometric_only: bool = False,
    calibration: str | None = None,
    frames: str | None = None,
    force: bool = False,
    progress: Callable[[str, int, int], None] | None = None,
) -> dict[str, Any]: ...
def reconstruct(
    run: str,
    calibration: str,
    out: str,
    words: list[str],
    progress: Callable[[str, int, int], None] | None = None,
) -> dict[str, Any]: ...
def reconstruct_help() -> str: ...
def evaluate(recon: str, truth: str, *, margin_mm: float = 1.0) -> dict[str, Any]: ...
def evaluate_tracks(
    tracks: str, truth: str, *, match_mm: float = 1.0, align: bool = True
) -> dict[str, Any]: ...
def track(
    recon: str,
    out: str,
    *,
    kind: str = "zebrafish",
    method: str = "lap",
    search_mm: float = 1.5,
    max_gap: int = 5,
    channel: str | None = None,
    threshold: float | None = None,
    low_threshold: float | None = None,
    min_area_mm2: float | None = None,
    figures: bool = True,
    depth_mm: float = 2.3,
    length_mm: float = 4.0,
    split: bool = True,
    force: bool = False,
) -> dict[str, Any]: ...
