"""The mission file: its YAML schema, validation and one-line errors naming the field.

One schema serves every command (``simulate``, ``fly``, ``analyze``). Unknown keys are errors,
not silently ignored. Validation uses pydantic; its first error becomes a
:class:`~companion.errors.ConfigError` such as ``radio.shadowing_sigma_db: must be >= 0``.

Units are in the key names: metres (``_m``), degrees (``_deg``), hertz, dB, dBm, m/s. ENU is the
local east-north-up frame whose origin is ``origin`` (WGS84 latitude/longitude, altitude AMSL).
"""

from __future__ import annotations

import dataclasses
from pathlib import Path
from typing import Annotated, Any, Literal

import yaml
from pydantic import (
    BaseModel,
    ConfigDict,
    Field,
    ValidationError,
    field_validator,
    model_validator,
)

from companion.channel import PathLossModel, free_space_path_loss_db, noise_floor_dbm
from companion.choices import did_you_mean
from companion.errors import ConfigError
from companion.localization import STRATEGIES, SolverOptions
from companion.localization.area import AreaBox
from companion.localization.plausible_region import SurveyDomain
from companion.mission import StartCorner, SurveyArea, area_corners_enu_m
from companion.search import ActiveSearch
from companion.world import ANTENNAS, SimulatedWorld

Positive = Annotated[float, Field(gt=0)]
NonNegative = Annotated[float, Field(ge=0)]


class _Section(BaseModel):
    """A mission-file section: immutable, unknown keys rejected."""

    model_config = ConfigDict(extra="forbid", frozen=True)


class Origin(_Section):
    """Where the local ENU frame starts (the survey's south-west corner before rotation): a
    WGS84 point, or the vehicle's home (``home: true``, as SITL users need where the simulator
    starts somewhere else), moved by an optional offset in metres."""

    home: bool = False
    lat_deg: Annotated[float, Field(ge=-90, le=90)] | None = None
    lon_deg: Annotated[float, Field(ge=-180, le=180)] | None = None
    alt_m: float = 0.0
    offset_east_m: float = 0.0
    offset_north_m: float = 0.0

    @model_validator(mode="after")
    def _point_or_home(self) -> Origin:
        if not self.home and (self.lat_deg is None or self.lon_deg is None):
            raise ValueError("lat_deg: is required (with lon_deg) unless home: true")
        return self


class Survey(_Section):
    """The survey rectangle and its parallel tracks (metres, compass degrees)."""

    width_m: Positive = 300.0
    height_m: Positive = 300.0
    track_spacing_m: Positive = 30.0
    waypoint_spacing_m: Positive = 30.0
    heading_deg: Annotated[float, Field(ge=0, lt=360)] = 90.0
    start_corner: StartCorner = "south-west"

    def area(self) -> SurveyArea:
        """The planner's view of this section."""
        return SurveyArea(**self.model_dump())


class Flight(_Section):
    """Flight altitude above home (metres), ground speed (m/s), waypoint acceptance radius and
    the geofence: the farthest any waypoint may be from home (metres)."""

    altitude_m: Annotated[float, Field(gt=0, le=500)] = 20.0
    speed_m_s: Annotated[float, Field(gt=0, le=40)] = 10.0
    acceptance_radius_m: Annotated[float, Field(gt=0, le=50)] = 2.0
    max_distance_from_home_m: Positive = 1000.0
    max_altitude_m: Annotated[float, Field(gt=0, le=500)] = 120.0
    max_waypoints: Annotated[int, Field(ge=1, le=65_535)] = 1000


class PathLoss(_Section):
    """Eq. (1) parameters; ``pl0_db`` omitted means free space at ``radio.frequency_hz``."""

    pl0_db: float | None = None
    d0_m: Positive = 1.0
    exponent: Annotated[float, Field(gt=0, le=10)] = 2.0


class Truth(_Section):
    """The simulated world where it differs from the model the estimators assume (simulated
    radio and ``companion simulate`` only; a real receiver ignores it). Each key left out is as
    assumed. ``exponent`` and ``pl0_db`` are the true eq. (1) parameters; ``antenna`` the
    receiving antenna's elevation pattern (``dipole``: a vertical dipole's null overhead);
    ``dropout_pct`` the share of readings lost at random (percent) and ``sensitivity_dbm`` the
    weakest power the receiver reports (below it a reading is lost; null = the noise floor)."""

    exponent: Annotated[float, Field(gt=0, le=10)] | None = None
    pl0_db: float | None = None
    antenna: Literal["isotropic", "dipole"] = "isotropic"
    dropout_pct: Annotated[float, Field(ge=0, le=100)] = 0.0
    sensitivity_dbm: float | None = None


class Radio(_Section):
    """The emitter, the channel and the receiver driver.

    ``shadowing_decorrelation_m`` is Gudmundson's decorrelation distance of the shadowing
    (metres; 0 = independent readings, the paper's model). ``sample_rate_hz`` > 0 reads the
    radio continuously at that rate along the whole path (0 = one reading per waypoint arrival,
    the paper's mode). ``min_quality`` drops readings whose driver-given detection quality is
    below it (null = keep every reading)."""

    frequency_hz: Positive = 2.4e9
    bandwidth_hz: Positive = 20e6
    tx_power_dbm: float = 20.0
    path_loss: PathLoss = PathLoss()
    shadowing_sigma_db: NonNegative = 2.0
    noise_figure_db: NonNegative = 6.0
    driver: str = "simulated"
    options: dict[str, Any] = Field(default_factory=dict)
    samples_per_reading: Annotated[int, Field(ge=1, le=10_000)] = 1
    dwell_s: Annotated[float, Field(ge=0, le=60)] = 0.0
    read_timeout_s: Annotated[float, Field(gt=0, le=600)] = 5.0
    simulated_target_enu_m: tuple[float, float, float] = (150.0, 150.0, 0.0)
    shadowing_decorrelation_m: NonNegative = 0.0
    truth: Truth = Truth()
    sample_rate_hz: Annotated[float, Field(ge=0, le=1000)] = 0.0
    min_quality: float | None = None

    @model_validator(mode="after")
    def _dwell_within_period(self) -> Radio:
        if self.sample_rate_hz > 0 and self.dwell_s * self.sample_rate_hz >= 1:
            raise ValueError(f"dwell_s: {self.dwell_s:g} s does not fit a reading every "
                             f"{1 / self.sample_rate_hz:g} s (sample_rate_hz); shorten it")
        return self

    def channel(self) -> PathLossModel:
        """The path-loss model of eq. (1) these settings describe."""
        pl0 = self.path_loss.pl0_db
        if pl0 is None:
            pl0 = free_space_path_loss_db(self.path_loss.d0_m, self.frequency_hz)
        return PathLossModel(
            tx_power_dbm=self.tx_power_dbm,
            pl0_db=pl0,
            d0_m=self.path_loss.d0_m,
            exponent=self.path_loss.exponent,
            shadowing_sigma_db=self.shadowing_sigma_db,
            noise_floor_dbm=noise_floor_dbm(self.bandwidth_hz, self.noise_figure_db),
        )

    def world(self) -> SimulatedWorld:
        """The simulated world these settings describe (docs/channel.md): the assumed channel
        with ``truth``'s exponent, PL0 and sensitivity where given, the truth's antenna and
        dropouts, and shadowing correlated over ``shadowing_decorrelation_m``."""
        assumed, truth = self.channel(), self.truth
        true_channel = dataclasses.replace(
            assumed,
            exponent=assumed.exponent if truth.exponent is None else truth.exponent,
            pl0_db=assumed.pl0_db if truth.pl0_db is None else truth.pl0_db,
            noise_floor_dbm=(assumed.noise_floor_dbm if truth.sensitivity_dbm is None
                             else truth.sensitivity_dbm))
        return SimulatedWorld(channel=true_channel,
                              decorrelation_m=self.shadowing_decorrelation_m,
                              antenna=ANTENNAS[truth.antenna], dropout_pct=truth.dropout_pct)


class Localization(_Section):
    """Strategy, linearisation reference and the paper's scoring parameters."""

    strategy: str = "CUM"
    reference: Literal["SRL", "DRL"] = "DRL"
    threshold_m: Positive = 20.0
    reliability_beta_m: NonNegative = 1.0
    target_up_m: float = 0.0
    min_anchor_spread_m: Positive = 2.0
    degenerate: Literal["no_fix", "min_norm"] = "no_fix"
    area_constraint: bool = True
    """The target lies inside the survey area (used by WLLS, ML, ML-PL0 and HYBRID only)."""
    bin_m: Positive = 10.0
    """With continuous sampling: readings are averaged (in dB) over each ``bin_m`` metres of
    travel into one anchor (docs/sampling.md)."""

    @field_validator("strategy", mode="before")
    @classmethod
    def _known_strategy(cls, value: Any) -> Any:
        """A registered strategy's name, in any case (``ml-ch`` is ML-CH)."""
        if not isinstance(value, str):
            return value
        known = {name.upper(): name for name in STRATEGIES}
        if value.strip().upper() not in known:
            raise ValueError(f"unknown {value!r}{did_you_mean(value, STRATEGIES)} (one of "
                             f"{', '.join(STRATEGIES)})")
        return known[value.strip().upper()]

    def solver(self, survey: Survey, anchor_span_m: float = 0.0) -> SolverOptions:
        """The solver options these settings describe, with ``survey``'s rectangle as the area
        constraint when ``area_constraint`` is on; ``anchor_span_m`` the metres of travel an
        anchor averages (``bin_m`` with continuous sampling, 0 at waypoints). ML-CH estimates
        the shadowing's decorrelation distance from its residuals (its region covers the error
        better so than with the world's own dc given: docs/localization.md)."""
        area = AreaBox.from_corners(area_corners_enu_m(survey.area()))
        return SolverOptions(min_anchor_spread_m=self.min_anchor_spread_m,
                             degenerate=self.degenerate,
                             area=area if self.area_constraint else None,
                             anchor_span_m=anchor_span_m)


class Simulation(_Section):
    """Defaults of ``companion simulate`` (each can be overridden on the command line)."""

    trials: Annotated[int, Field(ge=1, le=1_000_000)] = 1000
    grid: Annotated[int, Field(ge=1, le=101)] = 11
    targets: Literal["fixed", "grid", "both"] = "both"
    seed: Annotated[int, Field(ge=0)] = 1


class Search(_Section):
    """What the flight does once the survey has an estimate: ``lawnmower`` flies the whole
    survey; ``active`` re-plans to a short pattern around the estimate when its stated 95 %
    radius is below ``trigger_error_m`` (metres). The other keys size that pattern (metres; see
    docs/search.md); ``min_half_leg_m`` null means the flight altitude above the target."""

    mode: Literal["lawnmower", "active"] = "lawnmower"
    trigger_error_m: Positive = 45.0
    leg_points: Annotated[int, Field(ge=2, le=100)] = 41
    uncertainty_sigmas: Positive = 4.0
    min_half_leg_m: NonNegative | None = None
    max_half_leg_m: Positive = 150.0
    fallback_factor: Annotated[float, Field(ge=1)] = 1.0

    def active(self) -> ActiveSearch:
        """The planner's parameters (companion.search.ActiveSearch)."""
        return ActiveSearch(**self.model_dump(exclude={"mode"}))


class Link(_Section):
    """The vehicle link's MAVLink 2 signing (docs/security.md). ``signing_key_file``: a 32-byte
    key made by ``companion keygen`` (mode 0600; a relative path is from the working directory;
    null = an unsigned link); ``fly`` then runs the signing relay. ``require_signed``: drop
    unsigned frames from the vehicle. ``link_id``: the link id stamped on signed frames."""

    signing_key_file: str | None = None
    require_signed: bool = False
    link_id: Annotated[int, Field(ge=0, le=255)] = 0

    @model_validator(mode="after")
    def _key_named(self) -> Link:
        if self.signing_key_file is not None and not self.signing_key_file.strip():
            raise ValueError("signing_key_file: must name a file (or be null for no signing)")
        if self.require_signed and self.signing_key_file is None:
            raise ValueError("require_signed: needs link.signing_key_file (a key to check with)")
        return self


class Mission(_Section):
    """A whole mission file."""

    name: str = "mission"
    origin: Origin
    survey: Survey = Survey()
    flight: Flight = Flight()
    radio: Radio = Radio()
    localization: Localization = Localization()
    simulation: Simulation = Simulation()
    search: Search = Search()
    link: Link = Link()

    def solver(self) -> SolverOptions:
        """The solver options of the whole mission: ``localization`` over ``survey``, with, for
        continuous sampling, the bins' span (``localization.bin_m``) for ML-CH's covariance."""
        span = self.localization.bin_m if self.radio.sample_rate_hz > 0 else 0.0
        return self.localization.solver(self.survey, span)

    def domain(self) -> SurveyDomain:
        """Where a stated 95 % region is bounded by this survey's data: the survey rectangle
        (ENU metres) grown as :meth:`SurveyDomain.around` says, within the geofence."""
        return SurveyDomain.around(AreaBox.from_corners(area_corners_enu_m(self.survey.area())),
                                   self.flight.max_distance_from_home_m)


def parse_mission(data: Any, source: str = "mission") -> Mission:
    """Validate a parsed YAML document; raises ConfigError naming the first bad field."""
    if not isinstance(data, dict):
        raise ConfigError(source, "must be a mapping of sections (origin, survey, flight, ...)")
    try:
        return Mission.model_validate(data)
    except ValidationError as e:
        raise _config_error(e) from None


def load_mission(path: str | Path) -> Mission:
    """Read and validate a mission YAML file; every problem is a one-line ConfigError."""
    p = Path(path)
    try:
        text = p.read_text(encoding="utf-8")
    except OSError as e:
        raise ConfigError(str(p), f"cannot read the mission file ({e.strerror})") from None
    try:
        data = yaml.safe_load(text)
    except yaml.YAMLError as e:
        mark = getattr(e, "problem_mark", None)
        where = f"{p}:{mark.line + 1}:{mark.column + 1}" if mark else str(p)
        problem = getattr(e, "problem", None) or "not valid YAML"
        raise ConfigError(where, f"invalid YAML ({problem})") from None
    return parse_mission(data, str(p))


def with_overrides(mission: Mission, overrides: dict[str, Any]) -> Mission:
    """A copy with dotted-path overrides (``{"radio.shadowing_sigma_db": 4}``), re-validated."""
    data = mission.model_dump()
    for dotted, value in overrides.items():
        node = data
        *parents, leaf = dotted.split(".")
        for key in parents:
            node = node[key]
        node[leaf] = value
    return parse_mission(data)


_MESSAGES = {
    "greater_than": "must be > {gt:g}",
    "greater_than_equal": "must be >= {ge:g}",
    "less_than": "must be < {lt:g}",
    "less_than_equal": "must be <= {le:g}",
    "extra_forbidden": "unknown key (check the spelling; see missions/paper.yaml)",
    "missing": "is required",
    "float_parsing": "must be a number",
    "float_type": "must be a number",
    "int_parsing": "must be a whole number",
    "int_type": "must be a whole number",
    "int_from_float": "must be a whole number",
    "literal_error": "must be one of {expected}",
    "model_type": "must be a mapping",
    "dict_type": "must be a mapping",
    "tuple_type": "must be a list",
    "string_type": "must be a string",
    "bool_parsing": "must be true or false",
    "bool_type": "must be true or false",
}


def _section_keys(loc: list[str]) -> list[str]:
    """The keys the mission section at ``loc`` (a path of section names) accepts."""
    model: type[BaseModel] = Mission
    for key in loc:
        field_info = model.model_fields.get(key)
        inner = field_info.annotation if field_info is not None else None
        if not (isinstance(inner, type) and issubclass(inner, BaseModel)):
            return []
        model = inner
    return list(model.model_fields)


def _config_error(e: ValidationError) -> ConfigError:
    """The first pydantic error as a ConfigError with the dotted field path."""
    err = e.errors()[0]
    loc = [str(x) for x in err["loc"]]
    template = _MESSAGES.get(err["type"])
    if err["type"] == "value_error":
        # a section's own validators prefix their message with the offending key; a field's
        # validator is located at the field already
        message = str(err["ctx"]["error"])
        key, _, problem = message.partition(": ")
        if key in _section_keys(loc):
            return ConfigError(".".join([*loc, key]), problem)
        return ConfigError(".".join(loc), message)
    problem = template.format(**err.get("ctx", {})) if template else err["msg"].lower()
    if err["type"] == "extra_forbidden":
        problem = ("unknown key" + (did_you_mean(loc[-1], _section_keys(loc[:-1]))
                                    or " (check the spelling; see missions/paper.yaml)"))
    got = err.get("input")
    if err["type"] not in ("missing", "extra_forbidden") and not isinstance(got, dict | list):
        problem += f", got {got!r}"
    return ConfigError(".".join(loc) or "mission", problem)
