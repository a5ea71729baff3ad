"""Mission file validation: one-line errors naming the field."""

from __future__ import annotations

from pathlib import Path

import pytest
from pydantic import BaseModel

from companion.config import Mission, load_mission, parse_mission, with_overrides
from companion.errors import ConfigError

REPO = Path(__file__).resolve().parents[2]
ORIGIN = {"lat_deg": 35.7, "lon_deg": -78.7}


def test_paper_mission_loads() -> None:
    m = load_mission(REPO / "missions" / "paper.yaml")
    assert m.survey.width_m == 300
    assert m.localization.threshold_m == 20
    assert m.radio.channel().pl0_db == pytest.approx(40.05, abs=0.01)


@pytest.mark.parametrize(
    ("doc", "message"),
    [
        ({"origin": ORIGIN, "radio": {"shadowing_sigma_db": -1}},
         "radio.shadowing_sigma_db: must be >= 0"),
        ({"origin": ORIGIN, "radio": {"shadowng_sigma_db": 1}},
         "radio.shadowng_sigma_db: unknown key; did you mean 'shadowing_sigma_db'?"),
        ({"origin": ORIGIN, "radio": {"truth": {"Exponent": 4}}},
         "radio.truth.Exponent: unknown key; did you mean 'exponent'?"),
        ({"origin": ORIGIN, "zzzz": 1}, "zzzz: unknown key (check the spelling; see "),
        ({"origin": ORIGIN, "survey": {"width_m": 0}}, "survey.width_m: must be > 0"),
        ({"origin": ORIGIN, "radio": {"sample_rate_hz": 30, "dwell_s": 0.05}},
         "radio.dwell_s: 0.05 s does not fit a reading every 0.0333333 s"),
        ({"origin": ORIGIN, "flight": {"altitude_m": "high"}},
         "flight.altitude_m: must be a number"),
        ({"origin": ORIGIN, "localization": {"strategy": "CUMM"}},
         "localization.strategy: unknown 'CUMM'; did you mean 'CUM'? (one of CON,"),
        ({"origin": ORIGIN, "localization": {"reference": "XRL"}},
         "localization.reference: must be one of"),
        ({"origin": {"lat_deg": 95, "lon_deg": 0}}, "origin.lat_deg: must be <= 90"),
        ({"survey": {}}, "origin: is required"),
        ({"origin": {"lon_deg": 3}}, "origin.lat_deg: is required (with lon_deg) unless home"),
        ({"origin": ORIGIN, "simulation": {"trials": 2.5}}, "simulation.trials: must be a whole"),
    ],
)
def test_errors_name_the_field(doc: dict, message: str) -> None:
    with pytest.raises(ConfigError) as e:
        parse_mission(doc)
    assert str(e.value).startswith(message)
    assert "\n" not in str(e.value)


def test_not_a_mapping() -> None:
    with pytest.raises(ConfigError, match="must be a mapping"):
        parse_mission([1, 2])


def test_bad_yaml_names_line(tmp_path: Path) -> None:
    p = tmp_path / "m.yaml"
    p.write_text("origin:\n  lat_deg: [1,\n")
    with pytest.raises(ConfigError, match=r"m\.yaml:\d+:\d+: invalid YAML"):
        load_mission(p)


def test_missing_file(tmp_path: Path) -> None:
    with pytest.raises(ConfigError, match="cannot read the mission file"):
        load_mission(tmp_path / "nope.yaml")


def test_overrides_are_validated() -> None:
    m = parse_mission({"origin": ORIGIN})
    assert with_overrides(m, {"radio.shadowing_sigma_db": 4}).radio.shadowing_sigma_db == 4
    with pytest.raises(ConfigError, match=r"flight\.altitude_m: must be > 0"):
        with_overrides(m, {"flight.altitude_m": -3})


def test_origin_may_be_home_with_an_offset() -> None:
    m = parse_mission({"origin": {"home": True, "offset_east_m": -150, "offset_north_m": -150}})
    assert m.origin.home
    assert m.origin.lat_deg is None


@pytest.mark.parametrize("written", ["ml-ch", "Ml-Ch", " ML-CH "])
def test_a_strategy_name_is_read_in_any_case(written: str) -> None:
    m = parse_mission({"origin": ORIGIN, "localization": {"strategy": written}})
    assert m.localization.strategy == "ML-CH"


def test_every_mission_key_is_in_the_key_table() -> None:
    """docs/mission.md's table of mission keys names every key a mission file accepts."""
    rows = {line.split("|")[1].strip(" `"): line for line in
            (REPO / "docs" / "mission.md").read_text().splitlines() if line.startswith("| `")}
    for section, info in Mission.model_fields.items():
        model = info.annotation
        if not (isinstance(model, type) and issubclass(model, BaseModel)):
            continue
        assert section in rows, f"docs/mission.md has no row for {section}"
        for key in model.model_fields:
            assert f"`{key}`" in rows[section], f"docs/mission.md's {section} row leaves out {key}"
