"""A RadioDriver wrapper that stores each reading's IQ as SigMF (``companion fly --record-iq``).

One recording per flight, ``DIR/NAME.sigmf-data`` (complex float32, ``cf32_le``) and
``DIR/NAME.sigmf-meta``: one capture per reading, with its centre frequency (Hz), UTC time,
the antenna position the companion knew (ENU metres), the measured dBFS and dBm, the
calibration offset applied (dB), the gain (dB) and the clipping flag in the ``companion:``
extension. The metadata is rewritten (atomically) after every reading, so a flight cut short
leaves a valid recording of every reading so far; the ``sigmf`` driver replays it
(``match: waypoint``).
"""

from __future__ import annotations

import asyncio
import json
import logging
import os
from datetime import UTC, datetime
from pathlib import Path
from typing import Any, Protocol

from companion import __version__
from companion.errors import ConfigError
from companion.radio.driver import RadioReading
from companion.radio.iq_power import IqCapture, MeasureSettings, missing_package

log = logging.getLogger(__name__)

EXTENSION = {"name": "companion", "version": "0.1.0", "optional": True}


class CapturingRadio(Protocol):
    """A driver that can hand over the IQ behind a reading (IqRadio, SigMFReplay)."""

    knows_truth: bool
    settings: MeasureSettings

    async def capture(self, position_enu_m: tuple[float, float, float], samples: int,
                      dwell_s: float) -> IqCapture: ...

    async def close(self) -> None: ...


class IqRecorder:
    """Wraps a capturing driver: each ``read`` is passed through and its IQ appended to the
    SigMF recording ``directory / name``."""

    def __init__(self, radio: Any, directory: str | Path, name: str) -> None:
        if not hasattr(radio, "capture"):
            raise ConfigError("--record-iq", f"the {type(radio).__name__} driver has no IQ "
                                             "to record (use an SDR or sigmf driver)")
        try:
            import sigmf  # noqa: F401  (validated metadata needs it; fail before the flight)
        except ImportError as e:
            raise missing_package("sigmf", "sigmf", "--record-iq", e) from e
        self.radio: CapturingRadio = radio
        self.knows_truth = radio.knows_truth
        directory = Path(directory)
        directory.mkdir(parents=True, exist_ok=True)
        self.data_path = directory / f"{name}.sigmf-data"
        self.meta_path = directory / f"{name}.sigmf-meta"
        self.data_path.write_bytes(b"")
        self._captures: list[dict[str, Any]] = []
        self._samples_written = 0
        self._sample_rate_hz: float | None = None

    async def read(self, position_enu_m: tuple[float, float, float], samples: int,
                   dwell_s: float) -> RadioReading:
        """The wrapped driver's reading; its IQ is stored before it is returned."""
        capture = await self.radio.capture(position_enu_m, samples, dwell_s)
        await asyncio.to_thread(self._append, capture, position_enu_m)
        return capture.reading

    def _append(self, capture: IqCapture, position_enu_m: tuple[float, float, float]) -> None:
        self._sample_rate_hz = capture.sample_rate_hz
        power = capture.power
        self._captures.append({
            "core:sample_start": self._samples_written,
            "core:frequency": capture.center_hz,
            "core:datetime": datetime.now(UTC).strftime("%Y-%m-%dT%H:%M:%S.%fZ"),
            "companion:position_enu_m": [float(v) for v in position_enu_m],
            "companion:power_dbfs": power.power_dbfs,
            "companion:rssi_dbm": power.rssi_dbm,
            "companion:calibration_db": power.rssi_dbm - power.power_dbfs,
            "companion:gain_db": capture.gain_db,
            "companion:clipped": power.clipped,
        })
        with self.data_path.open("ab") as f:
            f.write(capture.iq.astype("<c8").tobytes())
            f.flush()
            os.fsync(f.fileno())
        self._samples_written += int(capture.iq.size)
        self._write_meta()

    def metadata(self) -> dict[str, Any]:
        """The SigMF metadata of the readings recorded so far."""
        settings = self.radio.settings
        return {
            "global": {
                "core:datatype": "cf32_le",
                "core:sample_rate": self._sample_rate_hz,
                "core:version": "1.2.0",
                "core:recorder": f"companion {__version__}",
                "core:extensions": [EXTENSION],
                "companion:bandwidth_hz": settings.bandwidth_hz,
                "companion:offset_hz": settings.offset_hz,
            },
            "captures": self._captures,
            "annotations": [],
        }

    def _write_meta(self) -> None:
        tmp = self.meta_path.with_suffix(".sigmf-meta.tmp")
        with tmp.open("w", encoding="utf-8") as f:
            json.dump(self.metadata(), f, indent=2)
            f.flush()
            os.fsync(f.fileno())
        os.replace(tmp, self.meta_path)

    async def close(self) -> None:
        """Close the wrapped driver."""
        log.info("recorded %d readings to %s", len(self._captures), self.meta_path)
        await self.radio.close()
