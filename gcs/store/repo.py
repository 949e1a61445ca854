"""The :class:`Store`: the only persistence API the service uses.

:class:`Store` owns the engine and its sessions; its methods come, one aggregate a module, from
mixins over :class:`gcs.store.base.StoreBase` (the transaction every method runs in, see
:mod:`gcs.store.base`), so callers keep one object:

- :mod:`gcs.store.fields`: fields and their obstacles;
- :mod:`gcs.store.plans`: plans;
- :mod:`gcs.store.missions`: missions, their vehicles, breakpoints, report and tlog path, and
  the missions a restart interrupted;
- :mod:`gcs.store.events`: the event log and its id cursor;
- :mod:`gcs.store.vehicle_states`: each vehicle's latest snapshot;
- :mod:`gcs.store.coverage`: coverage snapshots.

Conventions: an unknown id on a read, update or delete gives ``None`` / ``False`` (the API's
404); a new row that refers to a missing one raises :class:`MissingReferenceError` naming it;
a value the store will not keep raises :class:`InvalidValueError`. Listings are ordered oldest
first (stable under inserts, so limit/offset pages do not shift); events page by id cursor.
Input timestamps may be aware datetimes or ISO-8601 strings (naive means UTC); output ones are
UTC ISO-8601 strings.
"""

from __future__ import annotations

from sqlalchemy.engine import URL, make_url
from sqlalchemy.orm import sessionmaker

from gcs.store import db as _db
from gcs.store.base import MAX_PAGE
from gcs.store.coverage import CoverageMixin
from gcs.store.events import EventsMixin
from gcs.store.fields import FieldsMixin
from gcs.store.missions import INTERRUPTED_TEXT, MissionsMixin
from gcs.store.plans import PlansMixin
from gcs.store.vehicle_states import VehicleStatesMixin


class Store(FieldsMixin, PlansMixin, MissionsMixin, EventsMixin, VehicleStatesMixin, CoverageMixin):
    """Persistence of fields, plans, missions, events, vehicle states and coverage.

    ``Store(url)`` makes the engine (see :func:`gcs.store.db.make_engine`) and, unless
    ``migrate=False``, brings the schema to head first. Thread-safe: each call opens its own
    session. Call :meth:`close` (or use it as a context manager) to release the pool.
    """

    def __init__(self, url: str | URL = "sqlite:///gcs.db", *, migrate: bool = True) -> None:
        self.url = make_url(url)
        self.engine = _db.make_engine(self.url)
        if migrate:
            _db.migrate(self.engine)
        self._write = sessionmaker(self.engine, expire_on_commit=False)
        reader = self.engine.execution_options(**{_db.READ_ONLY: True})
        self._read = sessionmaker(reader, expire_on_commit=False)

    def close(self) -> None:
        """Close every pooled connection (the file can then be moved or reopened)."""
        self.engine.dispose()

    def __enter__(self) -> Store:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

    def __repr__(self) -> str:
        return f"Store({self.url.render_as_string(hide_password=True)!r})"


__all__ = ["INTERRUPTED_TEXT", "MAX_PAGE", "Store"]
