"""The live flight: the MAVSDK vehicle adapter, the live localizer and the flight loop."""
