"""Software-in-the-loop autopilots that speak MAVLink like PX4 v1.16 SITL (issue 4).

Each simulated vehicle behaves on the wire like a PX4 SITL instance (px4-wire.md): instance i
has system id i+1, sends MAVLink 2 to 127.0.0.1:(14540+i) and answers whoever talks to it;
PX4's modes, commands, offboard, mission/fence/rally and parameter protocols, failsafes and
telemetry rates. Inside, :mod:`gcs.control.model` (the paper's multirotor with spray-mass
depletion) flies under a PX4-like control cascade. MAVSDK, pymavlink and a real PX4 can be
swapped for one another by changing connection URLs only.

From Python (in-process, one thread)::

    from gcs.sim import FleetConfig, SimFleet
    with SimFleet(FleetConfig(count=5)) as fleet:        # real time, ports 14540..14544
        print([ep.mavsdk_url for ep in fleet.endpoints])  # udpin://127.0.0.1:14540 …
        fleet.inject("gps_loss:vehicle=2,duration=10")
        fleet.snapshot(0)                                 # ground truth for assertions

In a child process (own GIL; fault injection over the JSON control interface)::

    from gcs.sim.process import SimProcess
    with SimProcess(["--vehicles", "5", "--control-port", "0"]) as sim:
        sim.control().call("fault", spec="link_drop:vehicle=1,duration=5")

From the shell: ``gcs sim --vehicles 5 --home 47.3977,8.5456 [--wind 3,45] [--spacing 5]``
(:mod:`gcs.cli.sim`; also ``python -m gcs.sim``). Deterministic, faster than real time:
``SimFleet(cfg).advance(seconds)`` without sockets, or ``FleetConfig(speedup=k)`` on UDP.

Fidelity against px4-wire.md. Matched: HEARTBEAT identity (type 2, autopilot 12, base_mode
29/+128, custom_mode main<<16|sub<<24, STANDBY/ACTIVE, mavlink_version 3), DO_SET_MODE
semantics, AUTOPILOT_VERSION capabilities and version, every listed stream at its measured rate
(changeable by SET_MESSAGE_INTERVAL, one-shot by REQUEST_MESSAGE), bytewise INT32 parameters
and the listed defaults, UNSUPPORTED acks addressed to the sender, boot timing (heartbeat ~2 s,
position/home ~3.5 s, armable ~5.5 s; SYS_STATUS health from the same checks as arming),
auto-disarm after COM_DISARM_PRFLT, NAV_TAKEOFF param7 AMSL as given (NaN → MIS_TAKEOFF_ALT
above the current altitude; no minimum), offboard only with a live stream, the first peer
kept, ±0.5 m altitude wander at rest, a 10 m takeoff settling at ≈ 9.5–9.7 m.

Deliberately different (each explained where implemented): no FTP capability (there is no file
server), no OPEN_DRONE_ID_*, CURRENT_MODE or PROTOCOL_VERSION (not in pymavlink's common
dialect here), ≈ 75 parameters instead of ≈ 900 and no ``_HASH_CHECK``, garbage never claims
the link, an INT32 parameter set as REAL32 is read as a number, no RC (manual modes refused;
POSCTL only from MANUAL_CONTROL), a simplified failsafe framework, no jerk limit, geofence
prediction, rally points or terrain, the hover-thrust estimator replaced by the tank-mass
model, plus two extra streams: NAMED_VALUE_FLOAT "PUMP" (and "TANK_L" only with
``FleetConfig.report_tank``: PX4 reports no tank) and WIND_COV.

Modules: :mod:`.px4` (identity, modes, rates), :mod:`.autopilot` (one vehicle: its state, boot
and tick, made of :mod:`.link` (peer, parsing, sending), :mod:`.commands` (message routing, a
handler a command), :mod:`.offboard`, :mod:`.commander` (modes, arming, home), :mod:`.failsafe`,
:mod:`.params` (table and protocol), :mod:`.mission_protocol`, :mod:`.pump`, :mod:`.faults`
and :mod:`.telemetry`'s streams), :mod:`.mission` (storage, validation, fence),
:mod:`.telemetry` and :mod:`.sensors` (the messages), :mod:`.physics` (model, estimator,
ground) with :mod:`.cascade` (PX4's controllers), :mod:`.navigator` (auto modes) with
:mod:`.mission_flight`, :mod:`.wire` (fast MAVLink 2 framing), :mod:`.fleet` (sockets, clock,
loop), :mod:`.control` (JSON control interface), :mod:`.process` (a fleet in a child process).
"""

from gcs.sim.autopilot import Autopilot, BootTiming
from gcs.sim.control import ControlClient
from gcs.sim.faults import FaultKind, FaultSpec
from gcs.sim.fleet import Endpoint, FleetConfig, SimFleet
from gcs.sim.physics import NoiseConfig, WindConfig

__all__ = [
    "Autopilot",
    "BootTiming",
    "ControlClient",
    "Endpoint",
    "FaultKind",
    "FaultSpec",
    "FleetConfig",
    "NoiseConfig",
    "SimFleet",
    "WindConfig",
]
