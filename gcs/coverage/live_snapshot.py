"""Snapshots of the live map (:class:`SnapshotMixin` of :class:`gcs.coverage.live.LiveCoverage`).

Snapshots. :meth:`SnapshotMixin.snapshot` is ``np.savez_compressed`` of the counts, the grid
and per-vehicle state; ``last_pass`` is reduced to one bit per cell ("stamped by the vehicle's
open pass", the only thing a later stamp compares against), so a restarted service continues
the map exactly: :meth:`SnapshotMixin.restore` gives a map whose future behaves identically.
The dose map's ``dose_pass`` is reduced the same way. A closed pass (pump off after it) keeps
no bits: its id is never stamped again.

Layout (version 2; version 1 has no dose map, flows or target and restores with no dose):
``config`` = origin x, y, resolution, spray radius, max gap, max speed (NaN: none); ``shape``
= vehicles, rows, columns; the sprayable mask and the bits packed (``np.packbits``); the
planned paths, spray flags and measured deviations of all vehicles concatenated, with one
length per vehicle (−1: None). No pickles: ``np.load`` runs with ``allow_pickle=False``.
"""

from __future__ import annotations

import io
import math
import zipfile
from typing import Any, Self

import numpy as np

from gcs.coverage.raster import CoverageGrid

SNAPSHOT_VERSION = 2  # 2: dose map and flows (version 1 restores with no dose)


def _concat(arrs: list[np.ndarray | None], dtype: Any, width: int) -> np.ndarray:
    """The vehicles' arrays end to end (empty (0, width) or (0,) if none)."""
    parts = [a for a in arrs if a is not None]
    if not parts:
        return np.zeros((0, width) if width else 0, dtype=dtype)
    return np.concatenate(parts).astype(dtype)


def _lengths(arrs: list[np.ndarray | None]) -> np.ndarray:
    """Each vehicle's array length, −1 for None."""
    return np.array([-1 if a is None else len(a) for a in arrs], dtype=np.int64)


def _split(flat: np.ndarray, lengths: np.ndarray) -> list[np.ndarray | None]:
    """Inverse of :func:`_concat` with :func:`_lengths`."""
    out: list[np.ndarray | None] = []
    i = 0
    for m in lengths.tolist():
        if m < 0:
            out.append(None)
        else:
            out.append(flat[i : i + m].copy())
            i += m
    return out


class SnapshotMixin:
    """The whole map to bytes and back."""

    def _open_bits(self, marks: list[np.ndarray]) -> np.ndarray:
        """(n, bytes) per vehicle: the cells ``marks[v]`` gives its open pass, packed."""
        return np.stack(
            [
                np.packbits(marks[v] == self._pid[v])
                if self._last_on[v] and self._pid[v] > 0
                else np.zeros((self._ny * self._nx + 7) // 8, dtype=np.uint8)
                for v in range(self._n)
            ]
        )

    def snapshot(self) -> bytes:
        """The whole map and per-vehicle state, compressed (``np.savez_compressed``)."""
        for v in range(self._n):
            self._flush(v)
        n = self._n
        dev = [self._deviations(self._dev, v) for v in range(n)]
        sdev = [self._deviations(self._sdev, v) for v in range(n)]
        buf = io.BytesIO()
        np.savez_compressed(
            buf,
            version=np.int64(SNAPSHOT_VERSION),
            config=np.array(
                [
                    self._grid.origin[0],
                    self._grid.origin[1],
                    self._res,
                    self._radius,
                    self._max_gap,
                    math.nan if self._max_speed is None else self._max_speed,
                ]
            ),
            shape=np.array([n, self._ny, self._nx], dtype=np.int64),
            sprayable=np.packbits(self._grid.sprayable),
            passes=self._passes,
            dose=self._dose,
            last_q=np.array(self._last_q),
            last_v=np.array(self._last_v),
            target=np.array(math.nan if self._target is None else self._target),
            open_bits=self._open_bits(self._last),
            dose_bits=self._open_bits(self._dose_pid),
            has_last=np.array(self._has_last),
            last_t=np.array(self._last_t),
            last_xy=np.array([self._last_x, self._last_y]).T,
            last_on=np.array(self._last_on),
            pid=np.array(self._pid, dtype=np.int64),
            n_passes=np.array(self._n_passes, dtype=np.int64),
            air=np.array([self._first_air, self._last_air]).T,
            counters=np.array([self._samples, self._skipped], dtype=np.int64),
            plan_len=_lengths(self._plan_xy),
            plan_xy=_concat(self._plan_xy, float, 2),
            spray_len=_lengths(self._plan_on),
            spray_on=_concat(self._plan_on, bool, 0),
            dev_len=_lengths(dev),
            dev=_concat(dev, np.float32, 0),
            sdev_len=_lengths(sdev),
            sdev=_concat(sdev, np.float32, 0),
        )
        return buf.getvalue()

    @classmethod
    def restore(cls, data: bytes) -> Self:
        """The map a :meth:`snapshot` was taken of, ready to continue."""
        try:
            z = np.load(io.BytesIO(data), allow_pickle=False)
            version = int(z["version"]) if isinstance(z, np.lib.npyio.NpzFile) else None
        except (OSError, ValueError, KeyError, zipfile.BadZipFile) as e:
            raise ValueError(f"not a coverage snapshot: {e}") from e
        if version is None:
            raise ValueError("not a coverage snapshot: not an .npz archive")
        with z:
            if version not in (1, SNAPSHOT_VERSION):
                raise ValueError(f"unsupported coverage snapshot version {version}")
            ox, oy, res, radius, max_gap, max_speed = z["config"].tolist()
            n, ny, nx = z["shape"].tolist()
            sprayable = np.unpackbits(z["sprayable"], count=ny * nx).astype(bool)
            grid = CoverageGrid(
                origin=(ox, oy), resolution=res, sprayable=sprayable.reshape(ny, nx)
            )
            cov = cls.__new__(cls)
            target = float(z["target"]) if version >= 2 else math.nan
            cov._init(
                grid,
                radius,
                n,
                max_gap,
                None if math.isnan(max_speed) else max_speed,
                None if math.isnan(target) else target,
            )
            if version >= 2:
                cov._dose[...] = z["dose"]
                for v in range(n):
                    bits = np.unpackbits(z["dose_bits"][v], count=ny * nx).astype(bool)
                    cov._dose_pid[v][bits.reshape(ny, nx)] = z["pid"].tolist()[v]
                cov._last_q = z["last_q"].tolist()
                cov._last_v = z["last_v"].tolist()
            cov._set_plan(
                _split(z["plan_xy"], z["plan_len"]), _split(z["spray_on"], z["spray_len"])
            )
            cov._restore_state(z)
        return cov

    def _restore_state(self, z: Any) -> None:
        """Passes, open passes, per-vehicle state, counters and deviations from archive ``z``."""
        n, ny, nx = z["shape"].tolist()
        self._passes[...] = z["passes"]
        pid = z["pid"].tolist()
        bits = z["open_bits"]
        for v in range(n):
            stamped = np.unpackbits(bits[v], count=ny * nx).astype(bool).reshape(ny, nx)
            self._last[v][stamped] = pid[v]
        self._has_last = [bool(b) for b in z["has_last"]]
        self._last_t = z["last_t"].tolist()
        self._last_x = z["last_xy"][:, 0].tolist()
        self._last_y = z["last_xy"][:, 1].tolist()
        self._last_on = [bool(b) for b in z["last_on"]]
        self._pid = pid
        self._n_passes = z["n_passes"].tolist()
        self._first_air = z["air"][:, 0].tolist()
        self._last_air = z["air"][:, 1].tolist()
        self._samples, self._skipped = z["counters"].tolist()
        for v, d in enumerate(_split(z["dev"], z["dev_len"])):
            self._dev[v] = [d] if d is not None and d.size else []
        for v, d in enumerate(_split(z["sdev"], z["sdev_len"])):
            self._sdev[v] = [d] if d is not None and d.size else []
