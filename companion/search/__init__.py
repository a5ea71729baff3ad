"""The search: where to fly next once the survey has an estimate (pure numpy, no vehicle).

``companion fly --search active`` and ``companion simulate --search active`` both take their
rules from :mod:`companion.search.active`, so the simulation reproduces the flight.
"""

from companion.search.active import (
    ActiveSearch,
    Pattern,
    left_pattern,
    plan_pattern,
    should_replan,
)

__all__ = ["ActiveSearch", "Pattern", "left_pattern", "plan_pattern", "should_replan"]
