"""Radio drivers: one small async interface, the built-in drivers, and a registry above them."""

from companion.radio.driver import RadioDriver, RadioReading
from companion.radio.registry import driver_names, make_driver

__all__ = ["RadioDriver", "RadioReading", "driver_names", "make_driver"]
