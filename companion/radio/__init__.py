"""Radio drivers: one small async interface, a registry, and the built-in drivers."""

from companion.radio.driver import RadioDriver, RadioReading, driver_names, make_driver

__all__ = ["RadioDriver", "RadioReading", "driver_names", "make_driver"]
