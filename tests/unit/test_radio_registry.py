"""The radio driver registry: built-ins and plug-ins, all companion.radio_drivers entry points."""

from __future__ import annotations

import logging
import sys
import tomllib
from pathlib import Path

import pytest

from companion.channel import PathLossModel
from companion.cli import main
from companion.commands.radios import driver_status
from companion.errors import ConfigError
from companion.radio import driver_names, make_driver
from companion.radio import registry as registry_module
from companion.radio.driver import RadioContext
from companion.radio.registry import DISTRIBUTION, ENTRY_POINT_GROUP, registry
from companion.radio.simulated import SimulatedRadio

REPO = Path(__file__).resolve().parents[2]
BUILTINS = tomllib.loads((REPO / "pyproject.toml").read_text())["project"]["entry-points"][
    ENTRY_POINT_GROUP]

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


def install_plugin(where: Path, distribution: str, entry_points: dict[str, str],
                   modules: dict[str, str] | None = None) -> None:
    """A distribution as pip installs one: ``modules`` (name -> source) beside a dist-info
    whose entry_points.txt declares ``entry_points`` (name -> "module:factory") as drivers."""
    where.mkdir(parents=True, exist_ok=True)
    for name, source in (modules or {}).items():
        (where / f"{name}.py").write_text(source)
    dist = where / f"{distribution.replace('-', '_')}-1.0.dist-info"
    dist.mkdir()
    (dist / "METADATA").write_text(f"Metadata-Version: 2.1\nName: {distribution}\nVersion: 1.0\n")
    (dist / "entry_points.txt").write_text(
        f"[{ENTRY_POINT_GROUP}]\n" + "".join(f"{k} = {v}\n" for k, v in entry_points.items()))


def test_the_installed_builtins_are_the_ones_pyproject_declares() -> None:
    # fails on a checkout whose editable install predates a change of the drivers in
    # pyproject.toml: run `pip install -e .` again
    found = registry()
    builtin = {name: d.value for name, d in found.drivers.items() if d.builtin}
    assert builtin == BUILTINS
    assert driver_names()[: len(BUILTINS)] == sorted(BUILTINS)  # listed first, by name
    assert not found.shadowed


@pytest.mark.parametrize("name", sorted(BUILTINS))
def test_every_builtin_reports_a_status_and_names_an_unknown_option(name: str) -> None:
    status = {s.name: s for s in driver_status()}[name]
    assert status.reason
    with pytest.raises(ConfigError, match=r"^radio\.options\.no_such_option: unknown option"):
        make_driver(name, {"no_such_option": 1}, CONTEXT)


def test_an_unknown_driver_names_the_available_ones() -> None:
    with pytest.raises(ConfigError) as error:
        make_driver("hackrf", {}, CONTEXT)
    assert error.value.field == "radio.driver"
    assert error.value.problem == f"unknown driver 'hackrf'; available: {', '.join(driver_names())}"


def test_without_its_own_entry_points_the_errors_say_to_install(
        monkeypatch: pytest.MonkeyPatch, capsys: pytest.CaptureFixture[str]) -> None:
    # what a checkout sees that is not installed, or installed before the built-ins became
    # entry points (its metadata names another distribution's here)
    monkeypatch.setattr(registry_module, "DISTRIBUTION", "another-distribution")
    with pytest.raises(ConfigError, match=r"none of another-distribution's own drivers is "
                                          r"registered.*run `pip install -e \.`"):
        make_driver("hackrf", {}, CONTEXT)
    assert main(["radios"]) == 1
    assert "run `pip install -e .` in the checkout" in capsys.readouterr().err


NEVER_IMPORTED = "raise RuntimeError('a shadowed driver must never be imported')\n"


def test_a_plugin_cannot_shadow_a_builtin(tmp_path: Path, monkeypatch: pytest.MonkeyPatch,
                                          caplog: pytest.LogCaptureFixture,
                                          capsys: pytest.CaptureFixture[str]) -> None:
    install_plugin(tmp_path, "shadow-radio", {"simulated": "shadow_radio:ShadowRadio"},
                   {"shadow_radio": NEVER_IMPORTED})
    monkeypatch.syspath_prepend(str(tmp_path))
    assert driver_names().count("simulated") == 1
    with caplog.at_level(logging.WARNING, logger="companion.radio.registry"):
        radio = make_driver("simulated", {}, CONTEXT)
    assert isinstance(radio, SimulatedRadio)  # the built-in wins
    assert "shadow_radio:ShadowRadio (shadow-radio), which is never loaded" in caplog.text
    assert "shadow_radio" not in sys.modules
    rows = [s for s in driver_status() if s.name == "simulated"]
    assert [r.usable for r in rows] == [True, False]
    assert rows[1].reason == (
        "plug-in shadow_radio:ShadowRadio (shadow-radio) is shadowed by "
        f"{BUILTINS['simulated']} ({DISTRIBUTION}) and never loaded; rename it")
    assert main(["radios"]) == 0
    assert "shadow_radio:ShadowRadio (shadow-radio) is shadowed" in capsys.readouterr().out


async def test_between_plugins_the_first_on_sys_path_wins(tmp_path: Path,
                                                         monkeypatch: pytest.MonkeyPatch) -> None:
    install_plugin(tmp_path / "later", "later-radio", {"steady": "later_radio:ShadowRadio"},
                   {"later_radio": NEVER_IMPORTED})
    install_plugin(tmp_path / "first", "steady-radio", {"steady": "steady_radio:ConstantRadio"},
                   {"steady_radio": PLUGIN})
    monkeypatch.syspath_prepend(str(tmp_path / "later"))
    monkeypatch.syspath_prepend(str(tmp_path / "first"))
    assert [d.value for d in registry().shadowed] == ["later_radio:ShadowRadio"]
    radio = make_driver("steady", {"rssi_dbm": -40}, CONTEXT)
    assert (await radio.read((0.0, 0.0, 20.0), samples=1, dwell_s=0.0)).rssi_dbm == -40.0
    assert "later_radio" not in sys.modules


def test_a_plugin_that_does_not_load_breaks_only_its_own_name(
        tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    install_plugin(tmp_path, "broken-radio", {"broken": "no_such_module:factory"})
    monkeypatch.syspath_prepend(str(tmp_path))
    with pytest.raises(ConfigError, match=r"^radio\.driver: the broken driver "
                                          r"\(no_such_module:factory, from broken-radio\) does "
                                          r"not load: ModuleNotFoundError"):
        make_driver("broken", {}, CONTEXT)
    assert isinstance(make_driver("simulated", {}, CONTEXT), SimulatedRadio)
    (status,) = [s for s in driver_status() if s.name == "broken"]
    assert not status.usable
    assert status.reason == ("plug-in no_such_module:factory does not load: "
                             "No module named 'no_such_module'")


def test_a_plugin_module_may_report_its_status(tmp_path: Path,
                                               monkeypatch: pytest.MonkeyPatch) -> None:
    source = PLUGIN + "\n\ndef status():\n    return False, 'no constant box attached'\n"
    install_plugin(tmp_path, "boxed-radio", {"boxed": "boxed_radio:ConstantRadio"},
                   {"boxed_radio": source})
    monkeypatch.syspath_prepend(str(tmp_path))
    (status,) = [s for s in driver_status() if s.name == "boxed"]
    assert (status.usable, status.reason) == (
        False, "plug-in boxed_radio:ConstantRadio: no constant box attached")
