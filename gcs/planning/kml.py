"""A field boundary from KML (Google Earth, QGIS, most farm-management tools) as GeoJSON.

:func:`kml_to_geojson` turns a KML document (or a KMZ archive) into a GeoJSON Feature that
:func:`gcs.planning.field_spec.field_from_spec` accepts; :func:`field_from_kml` does both and names
the KML place of any error the field parser finds.

Format and choices.

- Every ``Placemark`` that holds a ``Polygon`` (directly or in a ``MultiGeometry``, at any
  depth) contributes its polygons, in document order; one polygon gives a ``Polygon``, several a
  ``MultiPolygon``. ``outerBoundaryIs`` is the exterior, each ``innerBoundaryIs`` ring a hole
  (a no-spray zone). Points, paths and other geometry are ignored.
- Any KML namespace is accepted (2.2, ``earth.google.com/kml/2.x``, or none): elements are
  matched by local name. ``coordinates`` are ``lon,lat[,alt]`` tuples separated by any
  whitespace (spaces around the commas are tolerated); the altitude is dropped (spray height
  comes from the plan). Rings come out closed and exteriors counter-clockwise (RFC 7946).
- ``properties.name``: the Placemark's ``name`` if one Placemark gives the field, else the
  Document's, else the first polygonal Placemark's.
- Parsing uses :mod:`defusedxml` (no entity declarations, so no XXE or billion laughs). A
  document, or a KMZ's ``doc.kml`` (else its first ``.kml`` entry), larger than
  :data:`MAX_KML_BYTES` uncompressed is refused.

Errors are :class:`~gcs.planning.field.FieldError` with a location such as ``kml``,
``kmz`` or ``kml: Placemark 2: innerBoundaryIs 1`` (Placemarks counted from 1 over the whole
document, ``Polygon j`` added when a Placemark holds several).
"""

from __future__ import annotations

import io
import re
import zipfile
import zlib
from dataclasses import dataclass
from itertools import pairwise
from typing import Any
from xml.etree.ElementTree import Element, ParseError

import defusedxml
import defusedxml.ElementTree as DefusedET

from gcs.planning.field import Field, FieldError
from gcs.planning.field_spec import field_from_spec

MAX_KML_BYTES = 10_000_000
"""Largest KML document (or KMZ entry, uncompressed) accepted: 10 MB."""

_NUMBER = re.compile(r"[+-]?(?:\d+\.?\d*|\.\d+)(?:[eE][+-]?\d+)?")
_COMMA = re.compile(r"\s*,\s*")
_OTHER_GEOMETRY = frozenset({"Point", "LineString", "Model", "Track", "MultiTrack"})


def _local(tag: Any) -> str:
    """An element's tag without its namespace (comments and PIs have no string tag)."""
    return tag.rsplit("}", 1)[-1] if isinstance(tag, str) else ""


def _children(el: Element, name: str) -> list[Element]:
    return [c for c in el if _local(c.tag) == name]


def _descendants(el: Element, name: str) -> list[Element]:
    return [c for c in el.iter() if c is not el and _local(c.tag) == name]


def _name_of(el: Element) -> str:
    names = _children(el, "name")
    return (names[0].text or "").strip() if names else ""


def _unpack(data: bytes) -> bytes:
    """The KML inside a KMZ (zip) archive."""
    try:
        with zipfile.ZipFile(io.BytesIO(data)) as zf:
            entries = [i for i in zf.infolist() if not i.is_dir()]
            kmls = [i for i in entries if i.filename.lower().endswith(".kml")]
            doc = next((i for i in kmls if i.filename.lower() == "doc.kml"), None)
            doc = doc or (kmls[0] if kmls else None)
            if doc is None:
                raise FieldError("kmz", "the archive holds no doc.kml (nor any .kml file)")
            if doc.file_size > MAX_KML_BYTES:
                raise FieldError(
                    "kmz",
                    f"{doc.filename} is {doc.file_size:,} bytes uncompressed; the limit is "
                    f"{MAX_KML_BYTES:,}",
                )
            with zf.open(doc) as f:
                out = f.read(MAX_KML_BYTES + 1)  # the header may lie: bound the read itself
    except (zipfile.BadZipFile, zipfile.LargeZipFile, RuntimeError, NotImplementedError) as e:
        raise FieldError("kmz", f"not a readable KMZ (zip) archive: {e}") from None
    except (EOFError, OSError, zlib.error) as e:
        raise FieldError("kmz", f"the KMZ archive is corrupt: {e}") from None
    if len(out) > MAX_KML_BYTES:
        raise FieldError("kmz", f"{doc.filename} exceeds {MAX_KML_BYTES:,} bytes uncompressed")
    return out


def _parse_xml(text: str | bytes) -> Element:
    if isinstance(text, bytes | bytearray):
        data = bytes(text)
        if data.startswith(b"PK"):
            data = _unpack(data)
        size = len(data)
    elif isinstance(text, str):
        data = text
        size = len(text) if len(text) > MAX_KML_BYTES else len(text.encode("utf-8"))
    else:
        raise FieldError("kml", f"expected KML text or bytes, got {type(text).__name__}")
    if size > MAX_KML_BYTES:
        raise FieldError("kml", f"the document is {size:,} bytes; the limit is {MAX_KML_BYTES:,}")
    try:
        return DefusedET.fromstring(data)
    except defusedxml.EntitiesForbidden as e:
        raise FieldError(
            "kml", f"entity declarations are not allowed (entity {e.name!r} declared)"
        ) from None
    except defusedxml.DefusedXmlException as e:
        raise FieldError("kml", f"DTDs and external references are not allowed ({e})") from None
    except ParseError as e:
        raise FieldError("kml", f"not well-formed XML ({e})") from None


def _ring(boundary: Element, loc: str) -> list[list[float]]:
    """The LinearRing of an outer/innerBoundaryIs as closed [[lon, lat], ...]."""
    rings = _descendants(boundary, "LinearRing")
    if len(rings) != 1:
        raise FieldError(loc, f"expected one LinearRing, found {len(rings)}")
    coords = _children(rings[0], "coordinates")
    text = (coords[0].text or "").strip() if coords else ""
    if not text:
        raise FieldError(loc, "the LinearRing has no coordinates")
    pts: list[list[float]] = []
    for k, tup in enumerate(_COMMA.sub(",", text).split(), start=1):
        parts = tup.rstrip(",").split(",")
        if len(parts) not in (2, 3):
            raise FieldError(loc, f"point {k} {tup!r} is not 'lon,lat' or 'lon,lat,alt'")
        for p in parts:
            if not _NUMBER.fullmatch(p):
                raise FieldError(loc, f"point {k} {tup!r}: {p!r} is not a number")
        lon, lat = float(parts[0]), float(parts[1])
        if not -180.0 <= lon <= 180.0:
            raise FieldError(loc, f"point {k} {tup!r}: longitude {lon} is outside [-180, 180]")
        if not -90.0 <= lat <= 90.0:
            raise FieldError(
                loc, f"point {k} {tup!r}: latitude {lat} is outside [-90, 90] (lat,lon swapped?)"
            )
        pts.append([lon, lat])
    distinct = {tuple(p) for p in pts}
    if len(distinct) < 3:
        raise FieldError(
            loc, f"a ring needs at least 3 distinct points, got {len(distinct)} ({text[:80]!r})"
        )
    if pts[0] != pts[-1]:
        pts.append(list(pts[0]))
    return pts


def _signed_area(ring: list[list[float]]) -> float:
    return 0.5 * sum(x0 * y1 - x1 * y0 for (x0, y0), (x1, y1) in pairwise(ring))


def _oriented(ring: list[list[float]], ccw: bool) -> list[list[float]]:
    return ring if (_signed_area(ring) > 0) == ccw else ring[::-1]


@dataclass
class _Parsed:
    feature: dict[str, Any]
    ring_locs: list[list[str]]  # [part][ring] → KML location


def _parse(text: str | bytes) -> _Parsed:
    root = _parse_xml(text)
    placemarks = [root] if _local(root.tag) == "Placemark" else _descendants(root, "Placemark")
    polygons: list[list[list[list[float]]]] = []
    ring_locs: list[list[str]] = []
    named: list[str] = []
    others: set[str] = set()
    for i, pm in enumerate(placemarks, start=1):
        polys = _descendants(pm, "Polygon")
        others.update(t for e in pm.iter() if (t := _local(e.tag)) in _OTHER_GEOMETRY)
        if not polys:
            continue
        named.append(_name_of(pm))
        for j, poly in enumerate(polys, start=1):
            where = f"kml: Placemark {i}" + (f": Polygon {j}" if len(polys) > 1 else "")
            outer = _children(poly, "outerBoundaryIs")
            oloc = f"{where}: outerBoundaryIs"
            if len(outer) != 1:
                raise FieldError(oloc, f"a Polygon needs one outerBoundaryIs, found {len(outer)}")
            rings = [_oriented(_ring(outer[0], oloc), ccw=True)]
            locs = [oloc]
            for k, inner in enumerate(_children(poly, "innerBoundaryIs"), start=1):
                iloc = f"{where}: innerBoundaryIs {k}"
                rings.append(_oriented(_ring(inner, iloc), ccw=False))
                locs.append(iloc)
            polygons.append(rings)
            ring_locs.append(locs)
    if not polygons:
        found = (
            f" (found {', '.join(sorted(others))}: draw the field as a polygon)" if others else ""
        )
        raise FieldError("kml", f"no Polygon found in {len(placemarks)} Placemark(s){found}")
    docs = [root] if _local(root.tag) == "Document" else _descendants(root, "Document")
    doc_name = _name_of(docs[0]) if docs else ""
    if len(named) == 1 and named[0]:
        name = named[0]
    else:
        name = doc_name or next((n for n in named if n), "")
    geometry: dict[str, Any] = (
        {"type": "Polygon", "coordinates": polygons[0]}
        if len(polygons) == 1
        else {"type": "MultiPolygon", "coordinates": polygons}
    )
    feature = {"type": "Feature", "geometry": geometry, "properties": {"name": name}}
    return _Parsed(feature, ring_locs)


def kml_to_geojson(text: str | bytes) -> dict[str, Any]:
    """A KML document (str or bytes; bytes starting ``PK`` are read as KMZ) → GeoJSON Feature.

    The Feature's geometry is a Polygon or MultiPolygon in lon/lat with holes, its properties
    ``{"name": ...}``; see the module docstring. Raises :class:`FieldError`.
    """
    return _parse(text).feature


_GEO_LOC = re.compile(r"geometry\.coordinates((?:\[\d+\])+)(.*)")


def _kml_location(loc: str, parsed: _Parsed) -> str:
    """A field parser location in the converted GeoJSON → the KML ring it came from.

    Point indices are not mapped (rings may have been reversed and closed); the field parser
    names the point in its message.
    """
    m = _GEO_LOC.fullmatch(loc)
    if not m:
        return "kml" if loc in ("", "geometry") else f"kml: {loc}"
    idx = [int(v) for v in re.findall(r"\d+", m.group(1))]
    multi = parsed.feature["geometry"]["type"] == "MultiPolygon"
    part, rest = (idx[0], idx[1:]) if multi else (0, idx)
    return parsed.ring_locs[part][rest[0] if rest else 0]


def field_from_kml(text: str | bytes, **kwargs: Any) -> Field:
    """Parse a KML/KMZ field boundary and validate it into a :class:`Field`.

    ``kwargs`` go to :func:`field_from_spec`. Geometry errors the field parser finds (edges
    crossing, a hole outside the exterior, …) are reported at their KML location.
    """
    parsed = _parse(text)
    try:
        return field_from_spec(parsed.feature, **kwargs)
    except FieldError as e:
        raise FieldError(_kml_location(e.location, parsed), e.message) from None
