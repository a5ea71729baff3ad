"""How fast a multicopter passes a fly-through waypoint: the corner speed of a turn.

The autopilots plan the speed at a fly-through waypoint so that the turn fits within its
acceptance radius: the arc tangent to both legs where they cross the acceptance circle has the
radius ``r * tan(alpha / 2)`` (``alpha`` the angle between the legs at the waypoint, 180 degrees
when straight on), and flying it at the acceleration ``a`` gives the speed
``sqrt(a * r * tan(alpha / 2))``: cruise speed straight on, zero for a U-turn, and 1.6 m/s
through a 90-degree corner with PX4's defaults (the trajectory acceleration 1.35 m/s^2,
NAV_ACC_RAD 2 m). The vehicle is accepted 2 m before the corner still braking toward it and
passes it at about 2 m/s, as PX4 does (docs/sitl_stub.md).
"""

from __future__ import annotations

import math


def corner_speed_m_s(
    leg_in_m: tuple[float, float],
    leg_out_m: tuple[float, float],
    acceptance_radius_m: float,
    accel_m_s2: float,
    cruise_m_s: float,
) -> float:
    """Speed (m/s, at most ``cruise_m_s``) at a waypoint between the legs ``leg_in_m`` and
    ``leg_out_m`` (east, north m: each leg's end minus its start)."""
    norm = math.hypot(*leg_in_m) * math.hypot(*leg_out_m)
    if norm < 1e-6:
        return 0.0
    cos_turn = (leg_in_m[0] * leg_out_m[0] + leg_in_m[1] * leg_out_m[1]) / norm
    sin_turn = abs(leg_in_m[0] * leg_out_m[1] - leg_in_m[1] * leg_out_m[0]) / norm
    # tan(alpha / 2) = cot(turn / 2) = (1 + cos turn) / sin turn, with turn = 180 deg - alpha
    if sin_turn < 1e-9:
        return cruise_m_s if cos_turn > 0.0 else 0.0
    half_angle_tan = (1.0 + cos_turn) / sin_turn
    return min(cruise_m_s, math.sqrt(accel_m_s2 * acceptance_radius_m * half_angle_tan))
