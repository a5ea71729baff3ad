"""The vehicle link's own layer below MAVSDK: MAVLink 2 message signing (key files, the frame
signature) and the signing relay that sits between MAVSDK and the vehicle (docs/security.md).

pymavlink is used here, as in ``sitl_stub`` and the log importers, only to split, decode and
check MAVLink frames; MAVSDK stays the one client that flies the vehicle."""
