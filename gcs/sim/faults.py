"""Injectable faults: what a test or the CLI can break, and when.

Kinds (``value`` meaning in brackets):

- ``link_drop``: the vehicle's UDP link is dead both ways for ``duration`` s (or until
  cleared). The autopilot keeps flying and its failsafes see the silence.
- ``packet_loss`` [percent, default 20]: each datagram in and out is dropped with that
  probability (seeded).
- ``gps_loss``: no GNSS fix; after 1 s the global position is invalid (PX4 dead-reckons
  longer, EKF2_NOAID_TOUT); modes that need position fall back to Descend.
- ``low_battery`` [remaining fraction, default 0.12]: the battery is set to that level once.
- ``empty_tank``: the spray tank is emptied once (the pump then runs dry).
- ``motor_failure`` [motor 1-4, default 1]: that motor produces no thrust from then on.

A fault starts ``at`` seconds after it is injected (CLI: after the simulator starts) and timed
kinds last ``duration`` seconds (None: until cleared). ``vehicle`` is an instance index or None
for all vehicles.

CLI / control-interface text form: ``KIND[:key=value,...]`` with keys ``vehicle``, ``at``,
``duration``, ``value``, e.g. ``gps_loss:vehicle=2,at=30,duration=10``.
"""

from __future__ import annotations

from dataclasses import dataclass
from enum import StrEnum


class FaultKind(StrEnum):
    LINK_DROP = "link_drop"
    PACKET_LOSS = "packet_loss"
    GPS_LOSS = "gps_loss"
    LOW_BATTERY = "low_battery"
    EMPTY_TANK = "empty_tank"
    MOTOR_FAILURE = "motor_failure"


TIMED = frozenset({FaultKind.LINK_DROP, FaultKind.PACKET_LOSS, FaultKind.GPS_LOSS})
DEFAULT_VALUE = {
    FaultKind.PACKET_LOSS: 20.0,
    FaultKind.LOW_BATTERY: 0.12,
    FaultKind.MOTOR_FAILURE: 1.0,
}


@dataclass(frozen=True)
class FaultSpec:
    """One fault to inject (see the module docstring)."""

    kind: FaultKind
    vehicle: int | None = None
    at: float = 0.0
    duration: float | None = None
    value: float | None = None

    def __post_init__(self) -> None:
        object.__setattr__(self, "kind", FaultKind(self.kind))
        if self.at < 0 or (self.duration is not None and self.duration < 0):
            raise ValueError("fault times must be non-negative")
        v = self.effective_value
        if self.kind == FaultKind.PACKET_LOSS and not 0.0 <= v <= 100.0:
            raise ValueError("packet_loss value is a percentage in [0, 100]")
        if self.kind == FaultKind.LOW_BATTERY and not 0.0 <= v <= 1.0:
            raise ValueError("low_battery value is a remaining fraction in [0, 1]")
        if self.kind == FaultKind.MOTOR_FAILURE and int(v) not in (1, 2, 3, 4):
            raise ValueError("motor_failure value is a motor number 1-4")

    @property
    def effective_value(self) -> float:
        return float(self.value) if self.value is not None else DEFAULT_VALUE.get(self.kind, 0.0)

    @staticmethod
    def parse(text: str) -> FaultSpec:
        """``KIND[:key=value,...]`` → FaultSpec; ValueError with the offending part."""
        kind_s, _, rest = text.strip().partition(":")
        try:
            kind = FaultKind(kind_s.strip())
        except ValueError:
            names = ", ".join(k.value for k in FaultKind)
            raise ValueError(f"unknown fault kind {kind_s!r} (one of {names})") from None
        kw: dict[str, float | int | None] = {}
        for part in filter(None, (p.strip() for p in rest.split(","))):
            key, eq, val = part.partition("=")
            key = key.strip()
            if not eq:
                raise ValueError(f"fault option {part!r} is not key=value")
            if key == "vehicle":
                kw["vehicle"] = None if val.strip() == "all" else int(val)
            elif key in ("at", "duration", "value"):
                kw[key] = float(val)
            else:
                raise ValueError(f"unknown fault option {key!r} (vehicle, at, duration, value)")
        return FaultSpec(kind, **kw)  # type: ignore[arg-type]

    def to_text(self) -> str:
        parts = []
        if self.vehicle is not None:
            parts.append(f"vehicle={self.vehicle}")
        if self.at:
            parts.append(f"at={self.at:g}")
        if self.duration is not None:
            parts.append(f"duration={self.duration:g}")
        if self.value is not None:
            parts.append(f"value={self.value:g}")
        return self.kind.value + (":" + ",".join(parts) if parts else "")


@dataclass
class ActiveFault:
    spec: FaultSpec
    start: float
    end: float | None
    applied: bool = False


class FaultState:
    """The faults of one vehicle at a given sim time."""

    def __init__(self) -> None:
        self.faults: list[ActiveFault] = []

    def add(self, spec: FaultSpec, now: float) -> ActiveFault:
        start = now + spec.at
        end = None if spec.duration is None else start + spec.duration
        f = ActiveFault(spec, start, end)
        self.faults.append(f)
        return f

    def clear(self, kind: FaultKind | None = None) -> None:
        self.faults = [f for f in self.faults if kind is not None and f.spec.kind != kind]

    def _active(self, kind: FaultKind, now: float) -> ActiveFault | None:
        for f in self.faults:
            if f.spec.kind == kind and f.start <= now and (f.end is None or now < f.end):
                return f
        return None

    def link_down(self, now: float) -> bool:
        return self._active(FaultKind.LINK_DROP, now) is not None

    def loss_fraction(self, now: float) -> float:
        f = self._active(FaultKind.PACKET_LOSS, now)
        return 0.0 if f is None else f.spec.effective_value / 100.0

    def gps_lost(self, now: float) -> bool:
        return self._active(FaultKind.GPS_LOSS, now) is not None

    def due_once(self, now: float) -> list[FaultSpec]:
        """One-shot faults whose time has come (each returned once)."""
        out = []
        for f in self.faults:
            if f.spec.kind in TIMED or f.applied or f.start > now:
                continue
            f.applied = True
            out.append(f.spec)
        return out

    def prune(self, now: float) -> None:
        self.faults = [
            f
            for f in self.faults
            if not (
                (f.end is not None and now >= f.end) or (f.applied and f.spec.kind not in TIMED)
            )
        ]

    def describe(self, now: float) -> list[str]:
        return [
            f.spec.to_text()
            for f in self.faults
            if f.start <= now and (f.end is None or now < f.end) and f.spec.kind in TIMED
        ]


class FaultEffects:
    """Faults injected into :class:`gcs.sim.autopilot.Autopilot` (mixed into it).

    Timed faults are asked about where they act (the link, the GPS fix); the one-shot ones are
    applied here once they are due: the battery set low, the tank emptied, a motor failed.
    """

    def inject(self, spec: FaultSpec, now: float) -> None:
        self.faults.add(spec, now)

    def clear_faults(self, kind: FaultKind | None = None) -> None:
        self.faults.clear(kind)
        if kind in (None, FaultKind.MOTOR_FAILURE):
            self.phys.motor_failed[self.i] = 0

    def _apply_one_shot_faults(self, now: float) -> None:
        for spec in self.faults.due_once(now):
            if spec.kind == FaultKind.LOW_BATTERY:
                self.phys.battery_wh[self.i] = spec.effective_value * self.vehicle.battery_wh
            elif spec.kind == FaultKind.EMPTY_TANK:
                self.phys.tank_l[self.i] = 0.0
            elif spec.kind == FaultKind.MOTOR_FAILURE:
                self.phys.motor_failed[self.i] = int(spec.effective_value)
        self.faults.prune(now)
