"""SigMF: the recorder's files round-trip through the sigmf package, and the sigmf driver
replays IQ made from the channel model with the simulated driver's ranges."""

from __future__ import annotations

import json
import math
from datetime import UTC, datetime, timedelta
from pathlib import Path

import numpy as np
import pytest
from sigmf import sigmffile
from sigmf.sigmffile import SigMFFile

from companion.config import load_mission
from companion.errors import ConfigError, ReceiverError
from companion.mission.pattern import parallel_track_enu_m
from companion.radio import make_driver
from companion.radio.driver import RadioContext
from companion.radio.iq_power import IqRadio, MeasureSettings
from companion.radio.recorder import IqRecorder
from companion.radio.sigmf_replay import SigMFReplay, open_recording
from companion.radio.simulated import SimulatedRadio

FS_HZ = 1.0e6
BW_HZ = 200e3
CAL_DB = -10.0
TONE_HZ = 37e3
MISSIONS = Path(__file__).parents[2] / "missions"


def tone(power_dbfs: float, n: int, seed: int = 0) -> np.ndarray:
    """A tone of ``power_dbfs`` plus a noise floor 60 dB under it, complex64."""
    rng = np.random.default_rng(seed)
    t = np.arange(n) / FS_HZ
    x = 10 ** (power_dbfs / 20) * np.exp(2j * np.pi * TONE_HZ * t)
    floor = 10 ** ((power_dbfs - 60) / 20) / math.sqrt(2)
    return (x + floor * (rng.normal(size=n) + 1j * rng.normal(size=n))).astype(np.complex64)


class ToneSource:
    """An IqSource whose k-th read is a tone of ``powers_dbfs[k]``."""

    sample_rate_hz = FS_HZ
    center_hz = 433.92e6
    gain_db = 20.0

    def __init__(self, powers_dbfs: list[float]) -> None:
        self.powers = list(powers_dbfs)

    def read_iq(self, n: int) -> np.ndarray:
        return tone(self.powers.pop(0), n)

    def close(self) -> None:
        pass


def settings() -> MeasureSettings:
    return MeasureSettings.from_options({"bandwidth_hz": BW_HZ, "calibration_db": CAL_DB})


def context() -> RadioContext:
    mission = load_mission(MISSIONS / "paper.yaml")
    return RadioContext(channel=mission.radio.channel(),
                        target_enu_m=mission.radio.simulated_target_enu_m, seed=7)


async def test_recorder_output_round_trips_through_sigmf(tmp_path: Path) -> None:
    recorder = IqRecorder(IqRadio(ToneSource([-20.0, -35.0]), settings()), tmp_path, "flight")
    positions = [(1.0, 2.0, 30.0), (5.0, 6.0, 30.0)]
    readings = [await recorder.read(p, samples=1, dwell_s=0.0) for p in positions]
    await recorder.close()

    recording = sigmffile.fromfile(str(tmp_path / "flight"))
    recording.validate()
    captures = recording.get_captures()
    assert len(captures) == 2
    assert captures[1]["companion:position_enu_m"] == [5.0, 6.0, 30.0]
    assert captures[0]["core:frequency"] == 433.92e6
    assert captures[1]["companion:rssi_dbm"] == pytest.approx(readings[1].rssi_dbm)
    assert recording.get_global_field("core:sample_rate") == FS_HZ
    np.testing.assert_array_equal(recording.read_samples_in_capture(0),
                                  tone(-20.0, 16 * 1024))

    replay = make_driver("sigmf", {"path": str(tmp_path / "flight.sigmf-meta")}, context())
    replayed = [await replay.read(p, 1, 0.0) for p in positions]
    assert [r.rssi_dbm for r in replayed] == pytest.approx([r.rssi_dbm for r in readings])
    with pytest.raises(ReceiverError, match="2 captures"):
        await replay.read(positions[0], 1, 0.0)

    by_position = make_driver("sigmf", {"path": str(tmp_path / "flight"), "match": "position"},
                              context())
    near_second = await by_position.read((5.5, 6.0, 29.0), 1, 0.0)
    assert near_second.rssi_dbm == pytest.approx(readings[1].rssi_dbm)


def write_recording(path: Path, powers_dbfs: list[float], seconds_apart: float) -> None:
    """A recording written with the sigmf package itself, one capture per power."""
    n = 8 * 1024
    np.concatenate([tone(p, n, seed=i) for i, p in enumerate(powers_dbfs)]).tofile(
        path.with_suffix(".sigmf-data"))
    meta = SigMFFile(data_file=str(path.with_suffix(".sigmf-data")),
                     global_info={"core:datatype": "cf32_le", "core:sample_rate": FS_HZ})
    start = datetime(2026, 6, 1, 12, 0, 0, tzinfo=UTC)
    for i in range(len(powers_dbfs)):
        when = start + timedelta(seconds=i * seconds_apart)
        meta.add_capture(i * n, metadata={"core:frequency": 915e6,
                                          "core:datetime": when.strftime("%Y-%m-%dT%H:%M:%S.%fZ")})
    meta.tofile(str(path.with_suffix(".sigmf-meta")))


async def test_replay_of_channel_model_iq_gives_the_simulated_ranges(tmp_path: Path) -> None:
    mission = load_mission(MISSIONS / "paper.yaml")
    waypoints = [tuple(map(float, w)) for w in
                 parallel_track_enu_m(mission.survey.area(), mission.flight.altitude_m)]
    simulated = SimulatedRadio(context())
    truth = [await simulated.read(w, 1, 0.0) for w in waypoints]  # type: ignore[arg-type]
    finite = [r.rssi_dbm for r in truth if math.isfinite(r.rssi_dbm)]
    assert len(finite) >= 10
    write_recording(tmp_path / "model", [r - CAL_DB for r in finite], seconds_apart=1.0)

    replay = make_driver("sigmf", {"path": str(tmp_path / "model"), "bandwidth_hz": BW_HZ,
                                   "calibration_db": CAL_DB}, context())
    readings = [await replay.read((0.0, 0.0, 0.0), 1, 0.0) for _ in finite]
    assert all(r.usable for r in readings)
    replayed = [r.rssi_dbm for r in readings]
    channel = mission.radio.channel()
    np.testing.assert_allclose(channel.distance_m(replayed), channel.distance_m(finite), atol=0.5)


async def test_time_match_picks_the_capture_due_at_the_elapsed_time(tmp_path: Path) -> None:
    write_recording(tmp_path / "timed", [-10.0, -20.0, -30.0], seconds_apart=2.0)
    now = [100.0]
    replay = SigMFReplay(open_recording(tmp_path / "timed"), settings(), match="time",
                         clock=lambda: now[0])
    levels = []
    for t in (100.0, 101.9, 102.1, 107.0):
        now[0] = t
        levels.append((await replay.read((0.0, 0.0, 0.0), 1, 0.0)).rssi_dbm - CAL_DB)
    assert levels == pytest.approx([-10.0, -10.0, -20.0, -30.0], abs=0.2)


def test_bad_recordings_name_the_field(tmp_path: Path) -> None:
    with pytest.raises(ConfigError, match="not a readable SigMF"):
        make_driver("sigmf", {"path": str(tmp_path / "nothing")}, context())
    (tmp_path / "x.sigmf-meta").write_text(json.dumps({"global": {}}))
    with pytest.raises(ConfigError, match=r"radio\.options\.match"):
        make_driver("sigmf", {"path": str(tmp_path / "x"), "match": "later"}, context())


def test_recorder_refuses_a_driver_without_iq(tmp_path: Path) -> None:
    with pytest.raises(ConfigError, match="no IQ"):
        IqRecorder(SimulatedRadio(context()), tmp_path, "flight")
