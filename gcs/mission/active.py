"""A mission flying in the service's process (:class:`ActiveMission`) and what the service refuses
(:class:`ServiceError`).
"""

from __future__ import annotations

import asyncio
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from gcs.coverage.live import LiveCoverage
from gcs.mission.runtime import MissionRuntime
from gcs.planning.field import Field
from gcs.planning.plan import Plan
from gcs.vehicle.tlog import TlogWriter


class ServiceError(RuntimeError):
    """A request the service refuses (the API turns it into 409/422): ``status`` and text."""

    def __init__(self, status: int, message: str) -> None:
        super().__init__(message)
        self.status = status
        self.message = message


@dataclass
class ActiveMission:
    """A mission flying in this process."""

    id: str
    plan: Plan
    field: Field
    vehicle_ids: list[str]
    runtime: MissionRuntime
    coverage: LiveCoverage
    tlog: TlogWriter | None
    tlog_path: Path | None
    task: asyncio.Task | None = None
    observer: asyncio.Task | None = None
    events_seen: int = 0
    transitions_seen: int = 0
    phases: list[str] = field(default_factory=list)
    state: str = "preflight"
    main_runtime: MissionRuntime | None = None  # the main passes (``runtime`` while re-flying)
    refly: list[dict[str, Any]] = field(default_factory=list)  # one entry per re-fly round

    def __post_init__(self) -> None:
        if self.main_runtime is None:
            self.main_runtime = self.runtime

    @property
    def main(self) -> MissionRuntime:
        assert self.main_runtime is not None
        return self.main_runtime
