"""Frames: WGS84 lon/lat ⇄ local ENU metres about a field origin ⇄ NED at the MAVLink edge.

Local frame (DESIGN §3). Planning and control work in a flat ENU frame about the field's origin
``(lon0, lat0)``: x east, y north, z up, metres. The horizontal map is PROJ's **ellipsoidal
azimuthal equidistant** projection on WGS84 centred on the origin::

    +proj=pipeline +step +proj=unitconvert +xy_in=deg +xy_out=rad
                   +step +proj=aeqd +lat_0=lat0 +lon_0=lon0 +ellps=WGS84

Why aeqd: ``ρ = √(x² + y²)`` is exactly the geodesic distance from the origin and
``atan2(x, y)`` exactly its azimuth, so home-relative ranges and bearings are true; x/y lie on
the ground surface (a topocentric ENU of points on the ellipsoid would dip by ``ρ²/2R``, 2 m at
5 km, and foreshorten x/y). It is PX4's own local projection (``MapProjection``, a spherical
aeqd) done on the ellipsoid. Error: the scale across the radial direction is
``k = (ρ/R)/sin(ρ/R) ≈ 1 + ρ²/(6R²)``, ≤ 1.03e-7 within 5 km of the origin, i.e. a distance or
length measured in the plane is at most 0.1 mm per km too long (≤ 0.5 mm over 5 km) and an area
at most 1e-7 too large — far below GNSS RTK noise (~2 cm). The inverse is exact to < 1e-8 m.
Altitude is not part of the map: z is metres above home and passes through unchanged.

Input ranges are not checked here (this is the vectorised hot path; lon outside ±180 wraps,
NaN propagates): validation belongs to :mod:`gcs.planning.field` and the API.

NED (MAVLink/PX4): ``(n, e, d) = (y, x, −z)``; the swap is its own inverse. Yaw: ENU yaw ψ is
measured from east counter-clockwise, NED yaw from north clockwise, so
``ψ_ned = π/2 − ψ_enu`` and back by the same formula, wrapped to (−π, π].
"""

from __future__ import annotations

import threading
from collections.abc import Callable
from typing import TypeVar

import numpy as np
import numpy.typing as npt
import pyproj
import shapely
from shapely.geometry.base import BaseGeometry

ArrayLike = npt.ArrayLike
Coord = np.ndarray | float
G = TypeVar("G", bound=BaseGeometry)

__all__ = [
    "LocalFrame",
    "enu_to_ned",
    "ned_to_enu",
    "wrap_pi",
    "yaw_enu_to_ned",
    "yaw_ned_to_enu",
]


_PER_THREAD = threading.local()
LATTICE_M = 10.0  # LocalFrame.track_to_lonlat's lattice spacing


def _transformer(lon0: float, lat0: float) -> pyproj.Transformer:
    """One transformer per origin and per thread (building one costs ~1 ms).

    A pyproj Transformer must not be used from two threads at once (calling one shared
    transformer from MAVSDK's callback threads crashed the process), so each thread keeps its
    own cache.
    """
    cache = getattr(_PER_THREAD, "cache", None)
    if cache is None:
        cache = _PER_THREAD.cache = {}
    key = (lon0, lat0)
    tr = cache.get(key)
    if tr is None:
        if len(cache) >= 256:
            cache.clear()
        tr = cache[key] = pyproj.Transformer.from_pipeline(
            "+proj=pipeline +step +proj=unitconvert +xy_in=deg +xy_out=rad "
            f"+step +proj=aeqd +lat_0={lat0!r} +lon_0={lon0!r} +ellps=WGS84"
        )
    return tr


def _out(a: np.ndarray, scalar: bool) -> np.ndarray | float:
    return float(a) if scalar else a


class LocalFrame:
    """WGS84 ⇄ local ENU metres about ``(lon0, lat0)`` (azimuthal equidistant, see module doc).

    Equal origins give equal frames; frames are immutable and hashable.
    """

    __slots__ = ("_lat0", "_lon0", "_tr")

    def __init__(self, lon0: float, lat0: float) -> None:
        lon0, lat0 = float(lon0), float(lat0)
        if not (np.isfinite(lon0) and -180.0 <= lon0 <= 180.0):
            raise ValueError(f"origin longitude {lon0} is outside [-180, 180]")
        if not (np.isfinite(lat0) and -90.0 <= lat0 <= 90.0):
            raise ValueError(f"origin latitude {lat0} is outside [-90, 90]")
        self._lon0 = lon0
        self._lat0 = lat0
        self._tr = _transformer(lon0, lat0)

    @property
    def lon0(self) -> float:
        return self._lon0

    @property
    def lat0(self) -> float:
        return self._lat0

    @property
    def origin(self) -> tuple[float, float]:
        """(lon, lat) of the frame origin, GeoJSON order."""
        return (self._lon0, self._lat0)

    def __repr__(self) -> str:
        return f"LocalFrame(lon0={self._lon0!r}, lat0={self._lat0!r})"

    def __eq__(self, other: object) -> bool:
        if not isinstance(other, LocalFrame):
            return NotImplemented
        return self.origin == other.origin

    def __hash__(self) -> int:
        return hash(("LocalFrame", self.origin))

    # -- points -----------------------------------------------------------------------------

    def to_enu(self, lon: ArrayLike, lat: ArrayLike) -> tuple[Coord, Coord]:
        """lon/lat degrees → (x east, y north) metres; arrays broadcast, scalars stay scalars."""
        lon_a, lat_a = np.broadcast_arrays(np.asarray(lon, float), np.asarray(lat, float))
        x, y = self._tr.transform(lon_a, lat_a)
        scalar = lon_a.ndim == 0
        return _out(np.asarray(x, float), scalar), _out(np.asarray(y, float), scalar)

    def to_lonlat(self, x: ArrayLike, y: ArrayLike) -> tuple[Coord, Coord]:
        """(x east, y north) metres → lon/lat degrees; inverse of :meth:`to_enu`."""
        x_a, y_a = np.broadcast_arrays(np.asarray(x, float), np.asarray(y, float))
        lon, lat = self._tr.transform(x_a, y_a, direction=pyproj.enums.TransformDirection.INVERSE)
        scalar = x_a.ndim == 0
        return _out(np.asarray(lon, float), scalar), _out(np.asarray(lat, float), scalar)

    def track_to_lonlat(
        self, x: ArrayLike, y: ArrayLike, spacing: float = LATTICE_M
    ) -> tuple[np.ndarray, np.ndarray]:
        """:meth:`to_lonlat` for many points close together (a plan's samples): the exact
        projection of a lattice ``spacing`` metres apart over their bounding box, bilinearly
        interpolated. The map is smooth (second derivatives ~ 1/R per metre), so the error is
        ≲ spacing²/(8R) — a few µm at 10 m, far below the plan's 1e-8° (1 mm) rounding; it is
        exact at the lattice nodes. Falls back to :meth:`to_lonlat` when the lattice would
        not be much smaller than the points."""
        xs, ys = np.asarray(x, float).ravel(), np.asarray(y, float).ravel()
        if xs.size == 0 or not (np.isfinite(xs).all() and np.isfinite(ys).all()):
            lon, lat = self.to_lonlat(xs, ys)
            return np.asarray(lon, float), np.asarray(lat, float)
        x0, y0 = float(xs.min()), float(ys.min())
        nx = int((float(xs.max()) - x0) // spacing) + 2
        ny = int((float(ys.max()) - y0) // spacing) + 2
        if nx * ny * 4 > xs.size or abs(self._lat0) > 80.0:  # near a pole lon is not smooth
            lon, lat = self.to_lonlat(xs, ys)
            return np.asarray(lon, float), np.asarray(lat, float)
        gx, gy = np.meshgrid(x0 + spacing * np.arange(nx), y0 + spacing * np.arange(ny))
        glon, glat = (np.asarray(a).reshape(gx.shape) for a in self.to_lonlat(gx, gy))
        glon = self._lon0 + (glon - self._lon0 + 180.0) % 360.0 - 180.0  # no jump at ±180°
        fx, fy = (xs - x0) / spacing, (ys - y0) / spacing
        i = np.minimum(fx.astype(int), nx - 2)
        j = np.minimum(fy.astype(int), ny - 2)
        u, v = (fx - i)[:, None], (fy - j)[:, None]
        nodes = np.stack([glon.ravel(), glat.ravel()], axis=1)  # (ny·nx, 2) lon, lat
        k = j * nx + i  # each point's lattice cell, by its lower-left node
        lonlat = (nodes[k] * (1 - u) + nodes[k + 1] * u) * (1 - v) + (
            nodes[k + nx] * (1 - u) + nodes[k + nx + 1] * u
        ) * v
        lon = lonlat[:, 0]
        return np.where(np.abs(lon) > 180.0, (lon + 180.0) % 360.0 - 180.0, lon), lonlat[:, 1]

    def points_to_enu(self, lonlat: ArrayLike) -> np.ndarray:
        """(N, 2|3) [lon, lat(, alt)] → (N, 2|3) [x, y(, z)]; a third column passes through."""
        p = np.array(lonlat, dtype=float, ndmin=2)
        out = p.copy()
        out[:, 0], out[:, 1] = self.to_enu(p[:, 0], p[:, 1])
        return out

    def points_to_lonlat(self, xy: ArrayLike) -> np.ndarray:
        """(N, 2|3) [x, y(, z)] → (N, 2|3) [lon, lat(, alt)]; a third column passes through."""
        p = np.array(xy, dtype=float, ndmin=2)
        out = p.copy()
        out[:, 0], out[:, 1] = self.to_lonlat(p[:, 0], p[:, 1])
        return out

    # -- shapely geometries -----------------------------------------------------------------

    def _map_geometry(
        self, geom: G, fn: Callable[[np.ndarray, np.ndarray], tuple[Coord, Coord]]
    ) -> G:
        def xy(coords: np.ndarray) -> np.ndarray:
            out = np.array(coords, dtype=float)
            a, b = fn(coords[:, 0], coords[:, 1])
            out[:, 0], out[:, 1] = a, b
            return out

        # Every vertex (holes, parts included); include_z=None keeps 2D as 2D and z as is.
        return shapely.transform(geom, xy, include_z=None)

    def geometry_to_enu(self, geom: G) -> G:
        """A shapely geometry in lon/lat → the same geometry in ENU metres (vertex-wise)."""
        return self._map_geometry(geom, self.to_enu)

    def geometry_to_lonlat(self, geom: G) -> G:
        """A shapely geometry in ENU metres → lon/lat (vertex-wise)."""
        return self._map_geometry(geom, self.to_lonlat)


# -- NED at the MAVLink edge -----------------------------------------------------------------


def enu_to_ned(xyz: ArrayLike) -> np.ndarray:
    """ENU vector(s) (..., 3) → NED: (n, e, d) = (y, x, −z). Positions, velocities, forces."""
    v = np.asarray(xyz, dtype=float)
    if v.shape[-1:] != (3,):
        raise ValueError(f"expected (..., 3) vectors, got shape {v.shape}")
    return np.stack([v[..., 1], v[..., 0], -v[..., 2]], axis=-1)


def ned_to_enu(ned: ArrayLike) -> np.ndarray:
    """NED vector(s) (..., 3) → ENU: (x, y, z) = (e, n, −d); the same swap as enu_to_ned."""
    return enu_to_ned(ned)


def wrap_pi(angle: ArrayLike) -> np.ndarray | float:
    """Angle(s) wrapped to (−π, π] (π stays π; −π becomes π)."""
    a = np.asarray(angle, dtype=float)
    w = np.pi - np.mod(np.pi - a, 2.0 * np.pi)
    return float(w) if a.ndim == 0 else w


def yaw_enu_to_ned(psi: ArrayLike) -> np.ndarray | float:
    """ENU yaw (from east, CCW) → NED yaw (from north, CW): π/2 − ψ, wrapped to (−π, π]."""
    return wrap_pi(np.pi / 2.0 - np.asarray(psi, dtype=float))


def yaw_ned_to_enu(psi_ned: ArrayLike) -> np.ndarray | float:
    """NED yaw → ENU yaw; the map π/2 − ψ is its own inverse."""
    return wrap_pi(np.pi / 2.0 - np.asarray(psi_ned, dtype=float))
