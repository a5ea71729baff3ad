"""The sweep file: a base mission, the axes to vary and the simulate settings; expanded into
grid points, each with a seed derived from its own parameters.

A sweep file (YAML)::

    base: ../paper.yaml            # the mission, relative to this file
    strategies: all                # or a list
    references: [SRL, DRL]
    seed: 1                        # base seed; each point's seed is derived from it
    overrides:                     # fixed changes to the base mission
      simulation.trials: 200
      simulation.targets: grid
    axes:                          # any dotted mission field: the grid is their product
      radio.shadowing_sigma_db: [0.5, 1, 2, 4]
      flight.altitude_m: [10, 20, 40]
"""

from __future__ import annotations

import hashlib
import itertools
import json
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import yaml

from companion.choices import names
from companion.config import Mission, load_mission, with_overrides
from companion.errors import ConfigError
from companion.localization import REFERENCES, STRATEGIES

KNOWN_KEYS = {"base", "strategies", "references", "seed", "overrides", "axes"}


@dataclass(frozen=True)
class GridPoint:
    """One point of the sweep: its axis values, id and seed."""

    values: dict[str, Any]
    seed: int

    @property
    def point_id(self) -> str:
        """A stable id: the canonical JSON of the axis values."""
        return json.dumps(self.values, sort_keys=True, separators=(",", ":"))


@dataclass(frozen=True)
class Sweep:
    """A parsed sweep: the base mission (with fixed overrides), what to evaluate, the points."""

    base: Mission
    strategies: tuple[str, ...]
    references: tuple[str, ...]
    axes: dict[str, list[Any]]
    points: list[GridPoint]


def point_seed(base_seed: int, values: dict[str, Any]) -> int:
    """A seed from the base seed and the point's own values, so a point re-run alone, or in a
    sweep with other axes order, draws the same noise."""
    text = f"{base_seed}:" + json.dumps(values, sort_keys=True, separators=(",", ":"))
    return int.from_bytes(hashlib.sha256(text.encode()).digest()[:8], "big") >> 1


def load_sweep(path: str | Path) -> Sweep:
    """Read and validate a sweep file; every problem is a one-line ConfigError."""
    p = Path(path)
    try:
        data = yaml.safe_load(p.read_text(encoding="utf-8"))
    except OSError as e:
        raise ConfigError(str(p), f"cannot read the sweep file ({e.strerror})") from None
    except yaml.YAMLError as e:
        raise ConfigError(str(p), f"invalid YAML ({getattr(e, 'problem', e)})") from None
    if not isinstance(data, dict):
        raise ConfigError(str(p), "must be a mapping with base, axes, ...")
    unknown = sorted(set(data) - KNOWN_KEYS)
    if unknown:
        raise ConfigError(f"sweep.{unknown[0]}",
                          f"unknown key; known: {', '.join(sorted(KNOWN_KEYS))}")
    if "base" not in data:
        raise ConfigError("sweep.base", "is required (the mission file to vary)")
    base = load_mission((p.parent / str(data["base"])).resolve())
    overrides = data.get("overrides") or {}
    axes = data.get("axes") or {}
    if not isinstance(overrides, dict) or not isinstance(axes, dict) or not axes:
        raise ConfigError("sweep.axes", "must map dotted mission fields to lists of values")
    for key, values in axes.items():
        if not isinstance(values, list) or not values:
            raise ConfigError(f"sweep.axes.{key}", "must be a non-empty list of values")
    base = with_overrides(base, overrides)
    strategies = _listed(data.get("strategies", "all"), list(STRATEGIES), "sweep.strategies")
    references = _listed(data.get("references", "all"), list(REFERENCES), "sweep.references")
    seed = data.get("seed", 1)
    if not isinstance(seed, int) or seed < 0:
        raise ConfigError("sweep.seed", "must be a whole number >= 0")
    keys = list(axes)
    points = [GridPoint(values=dict(zip(keys, combo, strict=True)),
                        seed=point_seed(seed, dict(zip(keys, combo, strict=True))))
              for combo in itertools.product(*(axes[k] for k in keys))]
    return Sweep(base, strategies, references, axes, points)


def _listed(value: Any, known: list[str], field: str) -> tuple[str, ...]:
    text = value if isinstance(value, str) else ",".join(str(v) for v in value)
    return names(text, known, field)


def point_mission(sweep: Sweep, point: GridPoint) -> Mission:
    """The base mission with the point's values and seed (validated: a bad value raises)."""
    return with_overrides(sweep.base, {**point.values, "simulation.seed": point.seed})
