"""Settings, in one place: environment variables ``GCS_*`` (or a ``.env`` file).

Vehicles are given as one list, ``GCS_VEHICLES``, a JSON array of objects::

    GCS_VEHICLES='[{"url": "udpin://0.0.0.0:14540", "backend": "mavsdk"},
                   {"url": "udpin://0.0.0.0:14541"}, "serial:///dev/ttyUSB0:57600"]'

A bare string is a URL with the default backend (``GCS_DEFAULT_BACKEND``). URLs are written the
MAVSDK way (``udpin://host:port``, ``udpout://host:port``, ``tcpout://host:port``,
``serial:///dev/ttyX:baud``); :func:`pymavlink_url` turns them into pymavlink's spelling, so one
list serves both backends and each vehicle picks its own. ``GCS_VEHICLE_URLS`` (comma-separated
URLs) is the short form for a fleet on one backend.

API keys: ``GCS_API_KEYS`` maps a key to a role, JSON ``{"key": "operator", ...}``; roles are
``farm-system`` and ``operator``. Keys are secrets (``SecretStr``): never printed or logged.
"""

from __future__ import annotations

import re
from pathlib import Path
from typing import Literal

from pydantic import BaseModel, Field, SecretStr, field_validator, model_validator
from pydantic_settings import BaseSettings, SettingsConfigDict

from gcs.planning.field import MAX_FIELD_AREA_M2

Backend = Literal["mavsdk", "pymavlink"]
Role = Literal["farm-system", "operator"]

_URL = re.compile(r"^(udpin|udpout|udp|tcpout|tcp|serial)://(.+)$")


class VehicleSpec(BaseModel):
    """One autopilot the service flies: where it is and which backend talks to it."""

    url: str = Field(description="MAVSDK-style connection URL, e.g. udpin://0.0.0.0:14540")
    backend: Backend | None = Field(None, description="None: the service's default backend")
    sys_id: int | None = Field(None, ge=1, le=255, description="claim only this system id")
    name: str | None = None

    @field_validator("url")
    @classmethod
    def _known_scheme(cls, v: str) -> str:
        m = _URL.match(v)
        if not m:
            raise ValueError(
                f"vehicle URL {v!r}: expected udpin://host:port, udpout://host:port, "
                "tcpout://host:port or serial:///dev/ttyX:baud"
            )
        rest = m.group(2)
        if m.group(1) != "serial" and not re.match(r"^[^:/]+:\d{1,5}$", rest):
            raise ValueError(f"vehicle URL {v!r}: expected host:port after the scheme")
        return v


def pymavlink_url(url: str) -> str:
    """MAVSDK spelling → pymavlink's (``udpin://h:p`` → ``udpin:h:p``, serial → device,baud)."""
    m = _URL.match(url)
    if not m:
        raise ValueError(f"vehicle URL {url!r}: unknown scheme")
    scheme, rest = m.groups()
    if scheme == "serial":
        dev, _, baud = rest.rpartition(":")
        return f"{dev},{baud}" if dev else rest
    return {
        "udpin": "udpin",
        "udp": "udpin",
        "udpout": "udpout",
        "tcpout": "tcp",
        "tcp": "tcp",
    }[scheme] + f":{rest}"


class Settings(BaseSettings):
    """The service's settings (``GCS_`` environment variables)."""

    model_config = SettingsConfigDict(env_prefix="GCS_", env_file=".env", extra="ignore")

    host: str = "127.0.0.1"
    port: int = Field(8000, ge=1, le=65535)
    database_url: str = "sqlite:///gcs.db"
    data_dir: Path = Path("data")  # tlogs, reports
    default_backend: Backend = "pymavlink"
    vehicles: list[VehicleSpec] = Field(default_factory=list)
    vehicle_urls: str = ""  # short form: comma-separated URLs on the default backend
    api_keys: dict[SecretStr, Role] = Field(default_factory=dict)
    auth_required: bool = True
    max_body_bytes: int = Field(2_000_000, ge=1024)
    max_field_area_m2: float = Field(MAX_FIELD_AREA_M2, gt=0)  # 200 ha: one mission's work
    coverage_resolution_m: float = Field(0.1, gt=0, le=5)
    time_scale: float = Field(1.0, gt=0, le=20, description="sim speed-up; 1 for real vehicles")
    rate_hz: float = Field(20.0, ge=5, le=50)
    ws_rate_hz: float = Field(5.0, gt=0, le=10)
    tile_url: str | None = None
    # how far each control mode's flight strays from the plan on these vehicles [m], measured
    # (bench/px4_vs_sim.py: PX4 SITL, max cross-track); a mission whose plan passes nearer an
    # obstacle than that plus the drone's half-span is refused. Empty: not checked.
    tracking_allowance_m: dict[Literal["trajectory", "smc"], float] = Field(default_factory=dict)
    drone_half_span_m: float = Field(0.75, ge=0, le=10)  # rotor tip from the centre [m]
    # the airframe's linear drag fed forward with the plan's velocity, identified in flight
    # from each vehicle's attitude and velocity (gcs.control.drag), from this prior [1/s]
    drag_feedforward: bool = True
    drag_prior_per_s: float = Field(0.0, ge=0, le=2)
    # the smc mode's gains (gcs.control.smc.SMCGains presets): "tuned" fits PX4 SITL's quad,
    # "autopilot" an airframe whose attitude loop lags ≈ 0.15 s (gcs.sim's 25 kg sprayer)
    smc_gains: Literal["tuned", "autopilot", "tuned-structure", "paper"] = "tuned"

    @field_validator("vehicles", mode="before")
    @classmethod
    def _bare_urls(cls, v: object) -> object:
        if isinstance(v, list):
            return [{"url": x} if isinstance(x, str) else x for x in v]
        return v

    @model_validator(mode="after")
    def _merge_short_form(self) -> Settings:
        extra = [u.strip() for u in self.vehicle_urls.split(",") if u.strip()]
        self.vehicles = [*self.vehicles, *(VehicleSpec(url=u) for u in extra)]
        return self

    def backend_of(self, spec: VehicleSpec) -> Backend:
        return spec.backend or self.default_backend


__all__ = ["Backend", "Role", "Settings", "VehicleSpec", "pymavlink_url"]
