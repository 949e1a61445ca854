"""What every part of :class:`gcs.store.repo.Store` stands on: the transaction, the check that a
referred row exists, timestamps in and out, and the checks of names and pages.

Every public method is one transaction (``with self._tx() as s:``): it commits on return and
rolls back on any exception, so a failure leaves nothing behind. Methods take and return plain
values and frozen records (:mod:`gcs.store.records`), never live ORM objects, so callers on any
thread of the API's pool can keep them. On SQLite, reading methods run in deferred transactions
and writing ones in ``BEGIN IMMEDIATE`` ones (see :mod:`gcs.store.db`), so concurrent writers
queue for the lock instead of failing.

:func:`_utc` reads the input timestamps and :func:`_iso` writes the output ones (the
conventions in :mod:`gcs.store.repo`). The underscored helpers are shared by the store's modules
only; they are not part of :mod:`gcs.store`'s API.
"""

from __future__ import annotations

from collections.abc import Iterator
from contextlib import contextmanager
from datetime import UTC, datetime
from typing import Any

from sqlalchemy.exc import IntegrityError, StatementError
from sqlalchemy.orm import Session, sessionmaker

from gcs.store.errors import (
    ConstraintError,
    InvalidValueError,
    MissingReferenceError,
    StoreError,
)
from gcs.store.models import utcnow

MAX_PAGE = 1000


# -- conversions and checks ----------------------------------------------------------------------


def _iso(dt: datetime) -> str:
    return (dt.replace(tzinfo=UTC) if dt.tzinfo is None else dt.astimezone(UTC)).isoformat()


def _iso_or_none(dt: datetime | None) -> str | None:
    return None if dt is None else _iso(dt)


def _utc(value: str | datetime | None, what: str) -> datetime:
    """An input timestamp as aware UTC (None: now)."""
    if value is None:
        return utcnow()
    if isinstance(value, str):
        try:
            value = datetime.fromisoformat(value)
        except ValueError as e:
            raise InvalidValueError(f"{what}: not an ISO-8601 timestamp: {value!r}") from e
    if not isinstance(value, datetime):
        raise InvalidValueError(f"{what}: expected a datetime or ISO-8601 string")
    return value.replace(tzinfo=UTC) if value.tzinfo is None else value.astimezone(UTC)


def _name(value: Any, what: str, max_len: int) -> str:
    if not isinstance(value, str) or not value.strip():
        raise InvalidValueError(f"{what}: expected a non-empty string, got {value!r}")
    if len(value) > max_len:
        raise InvalidValueError(f"{what}: longer than {max_len} characters")
    return value


def _page(limit: int, offset: int = 0) -> None:
    if not 1 <= limit <= MAX_PAGE:
        raise InvalidValueError(f"limit: expected 1..{MAX_PAGE}, got {limit}")
    if offset < 0:
        raise InvalidValueError(f"offset: expected ≥ 0, got {offset}")


class StoreBase:
    """The transaction (:meth:`_tx`) and the reference check (:meth:`_require`) of
    :class:`gcs.store.repo.Store`, whose ``__init__`` makes the two session makers; the
    per-aggregate mixins run every method in :meth:`_tx`."""

    _write: sessionmaker[Session]
    _read: sessionmaker[Session]

    @contextmanager
    def _tx(self, *, write: bool = True) -> Iterator[Session]:
        """One transaction: commit on success, roll back on any error (translated to ours)."""
        maker = self._write if write else self._read
        try:
            with maker() as s, s.begin():
                yield s
        except StoreError:
            raise
        except IntegrityError as e:
            raise ConstraintError(f"the database refused the write: {e.orig}") from e
        except StatementError as e:
            if isinstance(e.orig, StoreError):  # raised while binding, e.g. NaN in JSON
                raise e.orig from None
            if isinstance(e.orig, TypeError | ValueError):  # a value of the wrong type
                raise InvalidValueError(str(e.orig)) from e
            raise

    @staticmethod
    def _require(s: Session, row_type: type[Any], id_: Any, table: str) -> Any:
        row = s.get(row_type, id_)
        if row is None:
            raise MissingReferenceError(table, id_)
        return row


__all__ = ["MAX_PAGE", "StoreBase"]
