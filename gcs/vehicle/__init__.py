"""Vehicle layer: one :class:`~gcs.vehicle.link.VehicleLink` interface over MAVLink backends.

- :mod:`.telemetry`: the normalised per-vehicle state (:class:`VehicleState`) and its history.
- :mod:`.autopilot`: per-autopilot behaviour (PX4, ArduPilot) behind one small interface.
- :mod:`.link`: the async link interface the mission runtime uses.
- :mod:`.mavlink_link`: pymavlink backend (exact both-direction ``.tlog``; trims PX4's stream
  rates to what the state uses, so 5 links × 50 Hz setpoints keep p99 jitter under 5 ms).
- :mod:`.mavsdk_link`: MAVSDK v4 backend (one :class:`MavsdkHub` = one ``Mavsdk`` object, a
  connection per URL, plugins per system; its ``.tlog`` records what the backend sees).
- :mod:`.tlog`: the ``.tlog`` writer (pymavlink's ``mavutil`` reads it back).
"""
