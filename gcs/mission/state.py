"""Mission phases and their transitions (the runtime's state machine, no I/O).

Per vehicle: ``planned → preflight → takeoff → transit → spraying → returning → landed``, with
``aborted`` (operator abort: returned home) and ``failed`` (preflight refused, command refused,
lost and never recovered) as the other terminal phases. ``lost`` and ``paused`` are flags, not
phases: a lost vehicle keeps the phase it was lost in, so a resume knows where it was.
Allowed moves are listed in :data:`ALLOWED`; anything else raises :class:`TransitionError`
(a bug in the runtime, never silently accepted). Every transition carries a UTC ISO-8601 stamp,
a monotonic stamp and a reason.
"""

from __future__ import annotations

import time
from dataclasses import dataclass, field
from datetime import UTC, datetime
from enum import StrEnum


class Phase(StrEnum):
    PLANNED = "planned"
    PREFLIGHT = "preflight"
    TAKEOFF = "takeoff"
    TRANSIT = "transit"
    SPRAYING = "spraying"
    RETURNING = "returning"
    LANDED = "landed"
    ABORTED = "aborted"
    FAILED = "failed"


TERMINAL = frozenset({Phase.LANDED, Phase.ABORTED, Phase.FAILED})
_ANY_LIVE = {Phase.RETURNING, Phase.ABORTED, Phase.FAILED}
ALLOWED: dict[Phase, frozenset[Phase]] = {
    Phase.PLANNED: frozenset({Phase.PREFLIGHT, Phase.ABORTED, Phase.FAILED}),
    # → landed: a resume after refill refused at preflight (the breakpoint stays open)
    Phase.PREFLIGHT: frozenset({Phase.TAKEOFF, Phase.LANDED, Phase.ABORTED, Phase.FAILED}),
    # → landed: a resumed vehicle the autopilot would not arm (its breakpoint stays open)
    Phase.TAKEOFF: frozenset({Phase.TRANSIT, Phase.LANDED, *_ANY_LIVE}),
    Phase.TRANSIT: frozenset({Phase.SPRAYING, *_ANY_LIVE}),
    Phase.SPRAYING: frozenset({Phase.TRANSIT, *_ANY_LIVE}),
    Phase.RETURNING: frozenset({Phase.LANDED, Phase.ABORTED, Phase.FAILED}),
    Phase.LANDED: frozenset({Phase.PREFLIGHT}),  # a resume after refill starts again
    Phase.ABORTED: frozenset(),
    Phase.FAILED: frozenset(),
}


class TransitionError(RuntimeError):
    """A phase change the state machine does not allow."""


@dataclass(frozen=True)
class Transition:
    vehicle: int | None  # None: the mission itself
    src: Phase
    dst: Phase
    reason: str
    utc: str
    mono: float


@dataclass(frozen=True)
class Breakpoint:
    """Where a vehicle left its trajectory (low battery, empty tank, RTL-one, lost)."""

    vehicle: int
    mission_time: float
    enu: tuple[float, float, float]
    reason: str


@dataclass
class VehicleRun:
    """One vehicle's progress through the mission."""

    index: int
    phase: Phase = Phase.PLANNED
    lost: bool = False
    lost_at: float | None = None
    streaming: bool = False
    pump_on: bool = False
    pump_level: float = 0.0  # last commanded fraction of full flow
    pump_updates: int = 0  # flow changes while on (dose control), not in pump_events
    pump_events: list[tuple[float, bool, bool]] = field(default_factory=list)  # (τ, on, ok)
    transitions: list[Transition] = field(default_factory=list)

    def move(self, dst: Phase, reason: str, log: list[Transition] | None = None) -> Transition:
        if dst not in ALLOWED[self.phase]:
            raise TransitionError(f"vehicle {self.index}: {self.phase} → {dst} ({reason})")
        tr = Transition(
            self.index, self.phase, dst, reason, datetime.now(UTC).isoformat(), time.monotonic()
        )
        self.phase = dst
        self.transitions.append(tr)
        if log is not None:
            log.append(tr)
        return tr

    @property
    def done(self) -> bool:
        return self.phase in TERMINAL
