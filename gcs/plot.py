"""Pictures of plans: field, holes, obstacles with their zones, each drone's path.

Matplotlib (Agg); the format follows the file's extension (.svg, .png, .pdf).
"""

from __future__ import annotations

from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt
import numpy as np
from matplotlib.patches import Circle
from matplotlib.patches import Polygon as MplPolygon

from gcs.planning.field import CircleObstacle, Field
from gcs.planning.plan import Plan, effective_apf

DRONE_COLOURS = ("#1f77b4", "#d62728", "#2ca02c", "#9467bd", "#ff7f0e", "#8c564b", "#e377c2")


def _ring(ax: plt.Axes, coords: np.ndarray, **kw: object) -> None:
    ax.add_patch(MplPolygon(np.asarray(coords)[:, :2], closed=True, **kw))


def draw_plan(
    plan: Plan, field: Field, path: str | Path, flown: list[np.ndarray] | None = None
) -> Path:
    """Write a picture of ``plan`` over ``field``; spray-off stretches dashed."""
    out = Path(path)
    apf = effective_apf(plan.params)
    fig, ax = plt.subplots(figsize=(12, 8))
    for poly in field.polygons:
        _ring(
            ax, np.asarray(poly.exterior.coords), facecolor="#e8f3d8", edgecolor="#4a7a2a", lw=1.5
        )
        for hole in poly.interiors:
            _ring(
                ax,
                np.asarray(hole.coords),
                facecolor="#cfe3f5",
                edgecolor="#3a6ea5",
                lw=1,
                hatch="//",
            )
    for obs in field.obstacles:
        if isinstance(obs, CircleObstacle):
            ax.add_patch(Circle(obs.center, obs.radius, color="#555", alpha=0.8))
            ax.add_patch(
                Circle(obs.center, obs.radius + apf.clearance, fill=False, ec="#b00", lw=0.8)
            )
            ax.add_patch(
                Circle(
                    obs.center,
                    obs.radius + apf.clearance + apf.rho0,
                    fill=False,
                    ec="#b00",
                    ls=":",
                    lw=0.8,
                )
            )
        else:
            _ring(ax, np.asarray(obs.polygon.exterior.coords), facecolor="#555", alpha=0.8)
            grown = obs.polygon.buffer(apf.clearance)
            ax.plot(*grown.exterior.xy, color="#b00", lw=0.8)
            ax.plot(*grown.buffer(apf.rho0).exterior.xy, color="#b00", ls=":", lw=0.8)
    for d in plan.drones:
        s = d.samples
        x, y, spray = np.asarray(s.x), np.asarray(s.y), np.asarray(s.spray)
        colour = DRONE_COLOURS[d.index % len(DRONE_COLOURS)]
        ax.plot(x, y, color=colour, lw=0.7, ls=(0, (3, 3)), alpha=0.8)
        on = np.where(spray, y, np.nan)
        ax.plot(x, on, color=colour, lw=1.8, label=f"drone {d.index} ({d.role})")
    for i, track in enumerate(flown or []):
        ax.plot(
            track[:, 0],
            track[:, 1],
            color="k",
            lw=0.5,
            alpha=0.7,
            label="flown" if i == 0 else None,
        )
    m = plan.metrics
    ax.set_title(
        f"{plan.field_name or 'field'}: {len(plan.drones)} drones, {m.lane_count} lanes, "
        f"spray phase {m.spray_phase_time_s:.0f} s, "
        f"min clearance {m.min_obstacle_clearance_m or 0:.2f} m, "
        f"min separation {m.min_separation_m or 0:.2f} m"
    )
    ax.set_xlabel("east [m]")
    ax.set_ylabel("north [m]")
    ax.set_aspect("equal")
    ax.legend(loc="upper left", bbox_to_anchor=(1.01, 1.0), fontsize=8)
    ax.grid(True, lw=0.3, alpha=0.5)
    fig.tight_layout()
    out.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(out, dpi=110)
    plt.close(fig)
    return out
