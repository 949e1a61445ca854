"""agrifleet's ground-control mission service for fleets of crop-spraying drones.

Layers (README's table): planning, control and coverage are pure numpy logic; vehicle (MAVLink
over MAVSDK or pymavlink), sim (``gcs.sim``, the fast stand-in for PX4), store, mission (the
runtime flying a plan, the service around it), api and cli are the edges.
"""
