"""UAV flight companion for RF signal-source search and localization."""
