"""The service's store writes land in the order they were issued, cancelled or not."""

from __future__ import annotations

import asyncio
import threading
from pathlib import Path

from gcs.config import Settings
from gcs.mission.service import MissionService


class SlowStore:
    """A store whose first write blocks until released, as SQLite does under a lock."""

    def __init__(self) -> None:
        self.phase: dict[int, str] = {}
        self.release = threading.Event()
        self.calls = 0

    def update_vehicle(self, mission: str, i: int, *, phase: str, lost: bool) -> None:
        self.calls += 1
        if self.calls == 1:
            self.release.wait(5.0)
        self.phase[i] = phase


def test_a_cancelled_writer_cannot_overwrite_a_later_write(tmp_path: Path) -> None:
    store = SlowStore()
    settings = Settings(data_dir=str(tmp_path), vehicles=[])
    service = MissionService(settings, store)  # type: ignore[arg-type]

    async def scenario() -> None:
        # the observer writes "returning", is cancelled at the mission's end while its
        # write is still blocked; the end then writes "landed"
        observer = asyncio.create_task(
            service._store(store.update_vehicle, "m", 0, phase="returning", lost=False)
        )
        await asyncio.sleep(0.05)
        observer.cancel()
        final = asyncio.create_task(
            service._store(store.update_vehicle, "m", 0, phase="landed", lost=False)
        )
        await asyncio.sleep(0.05)
        store.release.set()
        await final

    asyncio.run(scenario())
    service._writer.shutdown(wait=True)
    assert store.phase == {0: "landed"}
    assert store.calls == 2
