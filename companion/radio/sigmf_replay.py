"""The ``sigmf`` driver: replay a SigMF recording, so a recorded flight re-runs offline.

Each capture segment of the recording is one reading. ``match: waypoint`` (the default) gives
the k-th reading the k-th capture, as the recorder (:mod:`companion.radio.recorder`) writes
them; ``match: time`` gives a reading the latest capture whose ``core:datetime`` is no later than
the time since the first reading (monotonic seconds) after the first capture's datetime;
``match: position`` the capture recorded nearest the antenna (``companion:position_enu_m``, so
a replayed flight that misses a waypoint stays in step).

Options: ``path`` (required: the recording, with or without the ``.sigmf-meta`` /
``.sigmf-data`` suffix), ``match``, and the measurement options of
:class:`~companion.radio.iq_power.MeasureSettings`. ``bandwidth_hz`` and ``offset_hz`` default
to the recording's ``companion:bandwidth_hz`` / ``companion:offset_hz``, and the dBFS -> dBm
offset to each capture's ``companion:calibration_db`` (what the recording receiver applied),
unless ``calibration_db`` is given. Needs the ``sigmf`` package, imported only here.
"""

from __future__ import annotations

import asyncio
import logging
import math
import time
from collections.abc import Callable
from dataclasses import dataclass
from datetime import datetime
from pathlib import Path
from typing import Any

import numpy as np

from companion.errors import ConfigError, ReceiverError
from companion.radio.driver import RadioContext, RadioReading
from companion.radio.iq_power import (
    Calibration,
    ComplexArray,
    IqCapture,
    MeasureSettings,
    check_options,
    missing_package,
)

log = logging.getLogger(__name__)

MATCHES = ("waypoint", "time", "position")
SUFFIXES = (".sigmf-meta", ".sigmf-data")


@dataclass(frozen=True, kw_only=True)
class Segment:
    """One capture of the recording: where its samples are, its centre (Hz), its start
    (seconds after the first capture, None without ``core:datetime``), the recorded
    calibration offset and gain (dB) and antenna position (ENU metres), None when not
    recorded."""

    index: int
    center_hz: float
    t_offset_s: float | None
    calibration_db: float | None
    gain_db: float | None
    position_enu_m: tuple[float, float, float] | None


def recording_base(path: str | Path) -> Path:
    """The recording's path without its SigMF suffix."""
    p = Path(path)
    return p.with_suffix("") if p.suffix in SUFFIXES else p


def _datetime(value: Any) -> datetime | None:
    """A capture's ``core:datetime``; None when absent or not ISO 8601 (logged)."""
    if not isinstance(value, str):
        return None
    try:
        return datetime.fromisoformat(value.replace("Z", "+00:00"))
    except ValueError:
        log.warning("ignoring core:datetime %r: not ISO 8601", value)
        return None


def open_recording(path: str | Path) -> Any:
    """The recording at ``path`` as a ``sigmf.SigMFFile``; ConfigError naming the package
    when sigmf is missing, or the path when it is not a readable recording."""
    try:
        from sigmf import sigmffile
        from sigmf.error import SigMFError
    except ImportError as e:
        raise missing_package("sigmf (pip install 'sssl-companion[sigmf]')", "sigmf", "sigmf",
                              e) from e
    base = recording_base(path)
    try:
        return sigmffile.fromfile(str(base))
    except (OSError, ValueError, KeyError, SigMFError) as e:
        raise ConfigError("radio.options.path", f"{base}: not a readable SigMF recording "
                                                f"({type(e).__name__}: {e})") from e


def _position(value: Any) -> tuple[float, float, float] | None:
    if isinstance(value, list) and len(value) == 3:
        return float(value[0]), float(value[1]), float(value[2])
    return None


class SigMFReplay:
    """A RadioDriver reading its IQ from a SigMF recording; the position is ignored."""

    knows_truth = False

    def __init__(self, recording: Any, settings: MeasureSettings, match: str = "waypoint",
                 calibration_given: bool = False,
                 clock: Callable[[], float] = time.monotonic) -> None:
        """``recording`` from :func:`open_recording`; ``calibration_given`` False applies each
        capture's recorded offset where it has one."""
        self._file = recording
        self.settings, self.match, self._clock = settings, match, clock
        self._calibration_given = calibration_given
        self.sample_rate_hz = float(self._file.get_global_field("core:sample_rate"))
        self.segments = self._segments()
        if match == "time" and any(s.t_offset_s is None for s in self.segments):
            raise ConfigError("radio.options.match", "'time' needs core:datetime in "
                                                     "every capture; use 'waypoint'")
        if match == "position" and any(s.position_enu_m is None for s in self.segments):
            raise ConfigError("radio.options.match", "'position' needs "
                                                     "companion:position_enu_m in every capture")
        self._readings = 0
        self._t0_s: float | None = None

    def _segments(self) -> list[Segment]:
        captures = self._file.get_captures()
        if not captures:
            raise ConfigError("radio.options.path", "the recording has no captures")
        times = [_datetime(c.get("core:datetime")) for c in captures]
        first = times[0]
        return [Segment(index=i, center_hz=float(c.get("core:frequency", 0.0)),
                        t_offset_s=None if t is None or first is None
                        else (t - first).total_seconds(),
                        calibration_db=c.get("companion:calibration_db"),
                        gain_db=c.get("companion:gain_db"),
                        position_enu_m=_position(c.get("companion:position_enu_m")))
                for i, (c, t) in enumerate(zip(captures, times, strict=True))]

    @staticmethod
    def from_options(options: dict[str, Any], context: RadioContext) -> SigMFReplay:
        """Factory for the registry (see the module docstring for the options)."""
        check_options(options, "sigmf", ("path", "match"))
        if "path" not in options:
            raise ConfigError("radio.options.path", "required: the SigMF recording to replay")
        match = options.get("match", "waypoint")
        if match not in MATCHES:
            raise ConfigError("radio.options.match", f"must be one of {', '.join(MATCHES)}")
        recording = open_recording(options["path"])
        recorded = {k: recording.get_global_field(f"companion:{k}")
                    for k in ("bandwidth_hz", "offset_hz")}
        merged = {**{k: v for k, v in recorded.items() if v is not None}, **options}
        settings = MeasureSettings.from_options(
            {k: v for k, v in merged.items() if k in MeasureSettings.OPTIONS})
        replay = SigMFReplay(recording, settings, match, "calibration_db" in options)
        settings.check_band(replay.sample_rate_hz)
        return replay

    def segment_for_reading(self, position_enu_m: tuple[float, float, float]) -> Segment:
        """The capture the next reading (at ``position_enu_m``) replays; ReceiverError past
        the end of a ``waypoint`` replay."""
        if self.match == "position":
            return min(self.segments, key=lambda s: math.dist(s.position_enu_m or (0, 0, 0),
                                                              position_enu_m))
        if self.match == "waypoint":
            if self._readings >= len(self.segments):
                raise ReceiverError(f"the recording has {len(self.segments)} captures; "
                                    f"reading {self._readings + 1} has none")
            return self.segments[self._readings]
        now_s = self._clock()
        self._t0_s = now_s if self._t0_s is None else self._t0_s
        elapsed_s = now_s - self._t0_s
        due = [s for s in self.segments if s.t_offset_s is not None and s.t_offset_s <= elapsed_s]
        return due[-1] if due else self.segments[0]

    def _samples(self, segment: Segment) -> ComplexArray:
        return np.asarray(self._file.read_samples_in_capture(segment.index), dtype=np.complex64)

    async def capture(self, position_enu_m: tuple[float, float, float], samples: int,
                      dwell_s: float) -> IqCapture:
        """Measure the next capture's IQ (read in a worker thread)."""
        segment = self.segment_for_reading(position_enu_m)
        self._readings += 1
        iq = await asyncio.to_thread(self._samples, segment)
        settings = self.settings
        if not self._calibration_given and segment.calibration_db is not None:
            settings = MeasureSettings(
                bandwidth_hz=settings.bandwidth_hz, offset_hz=settings.offset_hz,
                fft_size=settings.fft_size, blocks=settings.blocks,
                calibration=Calibration(offsets_db={0.0: float(segment.calibration_db)}))
        power = settings.measure(iq, self.sample_rate_hz)
        reading = RadioReading(rssi_dbm=power.rssi_dbm, samples=samples, saturated=power.clipped)
        return IqCapture(iq=iq, power=power, reading=reading, sample_rate_hz=self.sample_rate_hz,
                         center_hz=segment.center_hz, gain_db=segment.gain_db)

    async def read(self, position_enu_m: tuple[float, float, float], samples: int,
                   dwell_s: float) -> RadioReading:
        """One reading from the next capture (``samples`` and ``dwell_s`` are as recorded)."""
        return (await self.capture(position_enu_m, samples, dwell_s)).reading

    async def close(self) -> None:
        """Nothing to release (sigmf maps the data file read-only)."""


def status() -> tuple[bool, str]:
    """Whether SigMF replay can be used here, and why."""
    try:
        import sigmf
    except ImportError as e:
        return False, f"needs the sigmf package ({e})"
    return True, f"sigmf {sigmf.__version__}"
