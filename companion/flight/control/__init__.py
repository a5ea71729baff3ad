"""How the vehicle is flown, one module per control mode (``fly --control``).

:mod:`.base` is what they share; :mod:`.mission` uploads the survey and follows the autopilot's
progress, :mod:`.guided` sends a goto per waypoint, :mod:`.observe` never commands and measures
where the pilot flies. Each turns telemetry into arrivals for the runner to measure.
"""
