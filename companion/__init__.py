"""UAV flight companion for RF signal-source search and localization."""

__version__ = "0.1.0"
