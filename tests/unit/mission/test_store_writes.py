"""The service's store writes land in the order they were issued, cancelled or not."""

from __future__ import annotations

import asyncio
import threading
from pathlib import Path

from gcs.config import Settings
from gcs.mission.service import MissionService


class SlowStore:
    """A store whose first call blocks until released, as SQLite does under a lock."""

    def __init__(self) -> None:
        self.phase: dict[int, str] = {}
        self.calls: list[str] = []
        self.release = threading.Event()

    def update_vehicle(self, mission: str, i: int, *, phase: str, lost: bool) -> None:
        if not self.calls:
            self.release.wait(5.0)
        self.calls.append(phase)
        self.phase[i] = phase

    def add_coverage_snapshot(self, mission: str) -> None:
        if not self.calls:
            self.release.wait(5.0)
        self.calls.append("snapshot")


def _service(tmp_path: Path, store: SlowStore) -> MissionService:
    return MissionService(Settings(data_dir=str(tmp_path), vehicles=[]), store)  # type: ignore[arg-type]


def test_a_cancelled_running_write_cannot_overwrite_a_later_one(tmp_path: Path) -> None:
    """The observer writes "returning" and is cancelled at the mission's end while the write
    is blocked in the database; the end then writes "landed": "landed" must stay."""
    store = SlowStore()
    service = _service(tmp_path, store)

    async def scenario() -> None:
        db = service._db
        observer = asyncio.create_task(
            db(store.update_vehicle, "m", 0, phase="returning", lost=False)
        )
        await asyncio.sleep(0.05)
        observer.cancel()
        final = asyncio.create_task(db(store.update_vehicle, "m", 0, phase="landed", lost=False))
        await asyncio.sleep(0.05)
        store.release.set()
        await final
        await service.close()

    asyncio.run(scenario())
    assert store.calls == ["returning", "landed"] and store.phase == {0: "landed"}


def test_a_cancelled_queued_write_still_lands(tmp_path: Path) -> None:
    """The observer's "landed" waits behind a snapshot when the observer is cancelled: it
    must still be written (the observer has already noted the phase as written)."""
    store = SlowStore()
    service = _service(tmp_path, store)

    async def scenario() -> None:
        db = service._db
        snapshot = asyncio.create_task(db(store.add_coverage_snapshot, "m"))
        await asyncio.sleep(0.05)
        observer = asyncio.create_task(db(store.update_vehicle, "m", 0, phase="landed", lost=False))
        await asyncio.sleep(0.05)
        observer.cancel()
        await asyncio.sleep(0.05)
        store.release.set()
        await snapshot
        await service.close()  # waits for the queued writes

    asyncio.run(scenario())
    assert store.calls == ["snapshot", "landed"] and store.phase == {0: "landed"}
