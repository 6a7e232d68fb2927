"""The analysis verbs as the ``mcam`` command runs them: calibrate, reconstruct, evaluate,
track. ``reconstruct``, ``evaluate`` and ``track`` take every option of their command as a
keyword (see :func:`reconstruct_help`, :func:`evaluate_help`, :func:`track_help`), parsed by
the command's own parser."""

from __future__ import annotations

import os
import sys
from collections.abc import Callable
from typing import Any

from . import _mcam

PathLike = str | os.PathLike[str]


def calibrate(
    target: PathLike,
    out: PathLike,
    *,
    frame: int | None = None,
    raised: PathLike | None = None,
    raised_mm: float | None = None,
    photometric_only: bool = False,
    calibration: PathLike | None = None,
    frames: str | None = None,
    png: PathLike | None = None,
    force: bool = False,
    progress: bool | Callable[[str, int, int], None] = True,
) -> dict[str, Any]:
    """Calibrate from an acquisition of the flat target (``mcam calibrate``): poses,
    distortion and photometry, written to ``out`` (JSON) and returned as a dict.

    ``frame``: the snapshot (default the last). ``raised``, ``raised_mm``: the same target
    raised on a stage and its height, which fixes the height scale. ``photometric_only`` with
    ``calibration`` (and ``frames``, ``"A..B"`` or ``"a,b,c"``): refit only the photometry of
    an earlier calibration on a transmission-lit video's background. ``png``: a folder for
    ``residuals.png``, each camera's grey levels minus the other cameras' in the overlaps
    (the dict gains ``residual_figure``: its path and the largest RMS). ``force`` replaces
    ``out``. ``progress``: a tqdm bar of the fit's iterations (``True``), none, or a callable
    ``(stage, done, total)``."""
    callback, close = _progress(progress)
    try:
        return _mcam.calibrate(
            os.fspath(target),
            os.fspath(out),
            frame=frame,
            raised=None if raised is None else os.fspath(raised),
            raised_mm=raised_mm,
            photometric_only=photometric_only,
            calibration=None if calibration is None else os.fspath(calibration),
            frames=frames,
            png=None if png is None else os.fspath(png),
            force=force,
            progress=callback,
        )
    finally:
        close()


def _words(options: dict[str, Any]) -> list[str]:
    """Keywords as command-line options: ``h_max=1.5`` is ``--h-max=1.5``, ``True`` a flag,
    ``False`` ``--flag=false`` (left off if the command has the flag, refused by name if
    not), ``None`` nothing, a list ``A,B``."""
    words = []
    for key, value in options.items():
        flag = "--" + key.replace("_", "-")
        if value is None:
            continue
        if value is True:
            words.append(flag)
        elif value is False:
            words.append(f"{flag}=false")
        elif isinstance(value, (tuple, list)):
            words.append(f"{flag}={','.join(str(v) for v in value)}")
        else:
            words.append(f"{flag}={os.fspath(value) if isinstance(value, os.PathLike) else value}")
    return words


def _progress_bar(enabled: bool) -> tuple[Callable[[str, int, int], None] | None, Callable[[], None]]:
    """A progress callback drawing a tqdm bar per stage (training steps, frames), and a
    function closing it; nothing without tqdm or when not ``enabled``."""
    if not enabled:
        return None, lambda: None
    try:
        from tqdm.auto import tqdm
    except ImportError:
        return None, lambda: None
    state: dict[str, Any] = {"stage": None, "bar": None}

    def close() -> None:
        if state["bar"] is not None:
            state["bar"].close()
            state["bar"] = None

    def update(stage: str, done: int, total: int) -> None:
        if stage != state["stage"]:
            close()
            state["stage"] = stage
            state["bar"] = tqdm(total=total, desc=stage, unit=_UNITS.get(stage, "it"), file=sys.stderr)
        bar = state["bar"]
        bar.total = total
        bar.n = done
        bar.refresh()

    return update, close


def _progress(
    progress: bool | Callable[[str, int, int], None],
) -> tuple[Callable[[str, int, int], None] | None, Callable[[], None]]:
    if callable(progress):
        return progress, lambda: None
    return _progress_bar(bool(progress))


_UNITS = {"training": "step", "frames": "frame", "fitting": "iteration", "background": "snapshot"}


def reconstruct(
    run: PathLike,
    calibration: PathLike,
    out: PathLike,
    *,
    progress: bool | Callable[[str, int, int], None] = True,
    **options: Any,
) -> dict[str, Any]:
    """Reconstruct ``run`` with ``calibration`` into the store ``out`` (``mcam
    reconstruct``); returns the report (frames, method, composite size, pixel size, seconds
    per frame, previews).

    ``options`` are the command's options by name (``method="direct"``, ``h_max=1.5``,
    ``png="previews"``, ``cmap="viridis"``, ``clim=(-0.5, 1.5)``, ``format="plain"``,
    ``force=True``, ``steps=300``, ``model="net.bpk"``, ...): :func:`reconstruct_help` lists
    them all. ``progress``: a tqdm bar per stage where tqdm is installed (``True``), none
    (``False``), or a callable ``(stage, done, total)``.
    """
    callback, close = _progress(progress)
    try:
        return _mcam.reconstruct(
            os.fspath(run), os.fspath(calibration), os.fspath(out), _words(options), callback
        )
    finally:
        close()


def reconstruct_help() -> str:
    """Every option :func:`reconstruct` takes (``mcam reconstruct --help``'s)."""
    return _mcam.reconstruct_help()


def evaluate(path: PathLike, truth: PathLike | None = None, **options: Any) -> dict[str, Any]:
    """Score a reconstruction or tracks (``mcam evaluate PATH``), returning what ``--json``
    prints and the ``warnings``.

    A reconstruction against the simulated run it came from (``truth``): per frame the
    height RMSE where two cameras see, on the organisms, and the gauge blocks' accuracy and
    precision (Table S1) where the scene has them. Without ground truth, real gauge blocks:
    ``gauge_layout="blocks.toml"`` (matched by position) or ``gauge_heights=[1, 1.02, ...]``
    (found and matched by rank). Tracks (a :func:`track` folder or its table) against the
    run's organisms: precision, recall, MOTA, IDF1, identity switches and the position,
    head-height, heading, elevation and vergence errors. Other options: ``margin_mm``,
    ``png`` (a folder for ``gauge-blocks.png``), ``match_mm``, ``no_align``; all of them
    ``mcam evaluate``'s (:func:`evaluate_help`)."""
    if truth is not None:
        options = {"truth": truth, **options}
    return _mcam.evaluate(os.fspath(path), _words(options))


def evaluate_help() -> str:
    """Every option :func:`evaluate` takes (``mcam evaluate --help``'s)."""
    return _mcam.evaluate_help()


def evaluate_tracks(tracks: PathLike, truth: PathLike, **options: Any) -> dict[str, Any]:
    """Score tracks against the simulated run's organisms: :func:`evaluate` on a
    :func:`track` folder or its table (options ``match_mm``, ``no_align``)."""
    return evaluate(tracks, truth, **options)


def track(recon: PathLike, out: PathLike, **options: Any) -> dict[str, Any]:
    """Find, link and measure the organisms of a reconstruction (``mcam track``) into the
    folder ``out`` (``tracks.csv``, ``tracks.parquet``, ``detections.csv``,
    ``summary.json``, figures, and with ``video="tracks.mp4"`` or ``".png"`` a video);
    returns the summary and the ``warnings``. Options are ``mcam track``'s by name
    (:func:`track_help`): ``kind`` (``"zebrafish"``, ``"fly"``, ``"ant"``), ``method``
    (``"lap"``, ``"paper"``), ``search_mm``, ``max_gap``, ``channel``, ``threshold``,
    ``low_threshold``, ``min_area_mm2``, ``video``, ``video_fps``, ``video_width``,
    ``no_figures``, ``depth_mm``, ``length_mm``, ``no_split``, ``force``."""
    return _mcam.track(os.fspath(recon), os.fspath(out), _words(options))


def track_help() -> str:
    """Every option :func:`track` takes (``mcam track --help``'s)."""
    return _mcam.track_help()
