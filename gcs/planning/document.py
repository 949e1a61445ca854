"""The plan document (:class:`gcs.planning.plan.Plan`) from the stages' output.

Each drone's samples end at its own ``k_end`` (a drone with fewer re-fly legs lands sooner),
flown at the spray height, with lon/lat through the field's frame; its yaw is the formation's
along the route (:func:`gcs.planning.flight.formation_yaw`), held on re-fly legs. Positions,
velocities and accelerations are rounded to 0.1 mm (/s, /s²), times to 1 ms, yaw to 1e-4 rad,
lon/lat to 1e-8 degrees (about 1 mm).
"""

from __future__ import annotations

import numpy as np
import shapely

from gcs.geo import LocalFrame
from gcs.planning.field import Field
from gcs.planning.flight import YAW_RATE, Flight, formation_yaw
from gcs.planning.lanes import Band
from gcs.planning.plan import (
    DronePlan,
    Lane,
    Origin,
    Plan,
    PlanMetrics,
    PlanParams,
    Samples,
    SensitiveEdge,
)
from gcs.planning.plan_metrics import FleetSorties
from gcs.planning.pump import Tracks, segments
from gcs.planning.route import Route


def plan_drones(
    field: Field,
    params: PlanParams,
    band: Band,
    route: Route,
    flight: Flight,
    tracks: Tracks,
    fleet: FleetSorties,
) -> list[DronePlan]:
    """The document's drones: the tracks with the formation's yaw and the sortie breaks."""
    t = tracks.t
    yaw = formation_yaw(route, flight.s, params.dt, YAW_RATE)
    yaw = np.concatenate([yaw, np.full(len(t) - len(yaw), yaw[-1])])  # held on re-fly legs
    frame = LocalFrame(*field.origin)
    return drone_plans(
        frame, t, tracks.pos, tracks.vel, tracks.acc, yaw, tracks.flags, tracks.k_end,
        band.offsets, params.spray_height, fleet.breaks,
    )  # fmt: skip


def plan_document(
    field: Field, params: PlanParams, band: Band, drones: list[DronePlan], metrics: PlanMetrics
) -> Plan:
    """The plan: the field's frame and boundary, its lanes, drones, metrics, sensitive edges."""
    frame = LocalFrame(*field.origin)
    return Plan(
        field_name=field.name,
        origin=Origin(lon=field.origin[0], lat=field.origin[1]),
        boundary=shapely.geometry.mapping(frame.geometry_to_lonlat(field.boundary)),
        params=params,
        lanes=[
            Lane(index=ln.index, cell=ln.cell, start=ln.start, end=ln.end)
            for ln in band.lanes.lanes
        ],
        drones=drones,
        metrics=metrics,
        sensitive_edges=[
            SensitiveEdge(
                name=e.name,
                buffer_m=e.buffer_m,
                line=[(round(x, 4), round(y, 4)) for x, y in e.line],
                normals=[(round(float(a), 6) + 0.0, round(float(b), 6) + 0.0) for a, b in nrm],
            )
            for e, nrm in zip(field.sensitive, field.sensitive_normals(), strict=True)
        ],
    )


def drone_plans(
    frame: LocalFrame,
    t: np.ndarray,
    pos: np.ndarray,
    vel: np.ndarray,
    acc: np.ndarray,
    yaw: np.ndarray,
    flags: np.ndarray,
    k_end: np.ndarray,
    offsets: np.ndarray,
    height: float,
    breaks: list[list[float]] | None = None,
) -> list[DronePlan]:
    """The plan document's drones from the flight's (K, N, …) arrays: drone i's samples end
    at ``k_end[i]`` (its own share), flown at ``height``, with lon/lat through ``frame``."""
    n = pos.shape[1]
    # the columns every drone shares, made once and sliced per drone
    t_all, yaw_all = _r(t, 3), _r(yaw, 4)
    z_all, zeros = [round(float(height), 3)] * len(t), [0.0] * len(t)
    # one projection for every sample of every drone (a lattice: LocalFrame.track_to_lonlat)
    lon_all, lat_all = (
        np.reshape(a, pos.shape[:2]) for a in frame.track_to_lonlat(pos[..., 0], pos[..., 1])
    )
    drones = []
    for i in range(n):
        m = int(k_end[i]) + 1
        k = slice(0, m)  # a drone's samples end when its own share does
        drones.append(
            DronePlan(
                index=i,
                role="leader" if i == 0 else "follower",
                offset=(float(offsets[i, 0]), float(offsets[i, 1])),
                samples=Samples.model_construct(  # built here from floats: no re-validation
                    t=t_all[:m],
                    x=_r(pos[k, i, 0], 4),
                    y=_r(pos[k, i, 1], 4),
                    z=z_all[:m],
                    vx=_r(vel[k, i, 0], 4),
                    vy=_r(vel[k, i, 1], 4),
                    vz=zeros[:m],
                    ax=_r(acc[k, i, 0], 4),
                    ay=_r(acc[k, i, 1], 4),
                    az=zeros[:m],
                    yaw=yaw_all[:m],
                    spray=flags[k, i].tolist(),
                    lon=_r(lon_all[k, i], 8),
                    lat=_r(lat_all[k, i], 8),
                ),
                spray_segments=segments(t[k], flags[k, i]),
                sortie_breaks=[] if breaks is None else [round(b, 3) for b in breaks[i]],
            )
        )
    return drones


def _r(a: np.ndarray, nd: int) -> list[float]:
    return np.round(np.asarray(a, dtype=float), nd).tolist()
