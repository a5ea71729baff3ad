"""The radio driver registry: built-ins and plug-ins, all companion.radio_drivers entry points."""

from __future__ import annotations

from companion.channel import PathLossModel
from companion.radio import make_driver
from companion.radio.driver import RadioContext

CONTEXT = RadioContext(channel=PathLossModel(tx_power_dbm=0, pl0_db=40), target_enu_m=(0, 0, 0),
                       seed=0)


PLUGIN = '''
from companion.radio.driver import RadioReading


class ConstantRadio:
    knows_truth = False

    def __init__(self, options, context):
        self.rssi_dbm = float(options.get("rssi_dbm", -70.0))

    async def read(self, position_enu_m, samples, dwell_s):
        return RadioReading(rssi_dbm=self.rssi_dbm, samples=samples)

    async def close(self):
        pass
'''


async def test_third_party_driver_registers_through_entry_points(tmp_path, monkeypatch) -> None:
    # a real installed-distribution layout on sys.path: dist-info with entry_points.txt
    (tmp_path / "constant_radio.py").write_text(PLUGIN)
    dist = tmp_path / "constant_radio-1.0.dist-info"
    dist.mkdir()
    (dist / "METADATA").write_text("Metadata-Version: 2.1\nName: constant-radio\nVersion: 1.0\n")
    (dist / "entry_points.txt").write_text(
        "[companion.radio_drivers]\nconstant = constant_radio:ConstantRadio\n")
    monkeypatch.syspath_prepend(str(tmp_path))
    from companion.radio import driver_names

    assert "constant" in driver_names()
    radio = make_driver("constant", {"rssi_dbm": -55}, CONTEXT)
    reading = await radio.read((0.0, 0.0, 20.0), samples=3, dwell_s=0.0)
    assert (reading.rssi_dbm, reading.samples) == (-55.0, 3)
