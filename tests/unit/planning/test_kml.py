"""gcs.planning.kml: KML/KMZ field boundaries → GeoJSON → Field, and located errors."""

from __future__ import annotations

import io
import json
import zipfile
from pathlib import Path

import pytest
import shapely
from shapely.geometry import LinearRing, shape

from gcs.planning.field import FieldError
from gcs.planning.field_spec import field_from_spec
from gcs.planning.kml import MAX_KML_BYTES, field_from_kml, kml_to_geojson

EXAMPLES = Path(__file__).resolve().parents[3] / "examples"
KML22 = "http://www.opengis.net/kml/2.2"

# ~93 m × 89 m near the paper's origin, and a pond inside it
OUTER = [(114.650, 33.620), (114.651, 33.620), (114.651, 33.6208), (114.650, 33.6208)]
POND = [(114.6503, 33.6203), (114.6503, 33.6205), (114.6506, 33.6205), (114.6506, 33.6203)]
EAST = [(114.652, 33.620), (114.653, 33.620), (114.653, 33.6208), (114.652, 33.6208)]


def coords(ring: list[tuple[float, float]], sep: str = " ", alt: bool = True) -> str:
    closed = [*ring, ring[0]]
    return sep.join(f"{lon},{lat},0" if alt else f"{lon},{lat}" for lon, lat in closed)


def polygon(outer: str, *inner: str) -> str:
    holes = "".join(
        f"<innerBoundaryIs><LinearRing><coordinates>{c}</coordinates></LinearRing>"
        "</innerBoundaryIs>"
        for c in inner
    )
    return (
        f"<Polygon><outerBoundaryIs><LinearRing><coordinates>{outer}</coordinates>"
        f"</LinearRing></outerBoundaryIs>{holes}</Polygon>"
    )


def placemark(geometry: str, name: str = "") -> str:
    return f"<Placemark>{f'<name>{name}</name>' if name else ''}{geometry}</Placemark>"


def kml(*placemarks: str, ns: str | None = KML22, doc_name: str = "Farm") -> str:
    xmlns = f' xmlns="{ns}"' if ns else ""
    return (
        f'<?xml version="1.0" encoding="UTF-8"?>\n<kml{xmlns}><Document>'
        f"<name>{doc_name}</name>{''.join(placemarks)}</Document></kml>"
    )


def kmz(files: dict[str, bytes | str]) -> bytes:
    buf = io.BytesIO()
    with zipfile.ZipFile(buf, "w", zipfile.ZIP_DEFLATED) as zf:
        for name, data in files.items():
            zf.writestr(name, data)
    return buf.getvalue()


def field_error(text: str | bytes) -> FieldError:
    with pytest.raises(FieldError) as e:
        kml_to_geojson(text)
    return e.value


SIMPLE = kml(placemark(polygon(coords(OUTER)), name="North"))


# -- round trip ---------------------------------------------------------------------------------


def test_paper_field_round_trip_kml_geojson_field() -> None:
    paper = json.loads((EXAMPLES / "paper_field.geojson").read_text())
    ring = paper["geometry"]["coordinates"][0]
    text = "\n\t\t".join(f"{lon!r},{lat!r},0" for lon, lat in ring)
    doc = kml(placemark(polygon(text), name="paper"), doc_name="examples")

    feature = kml_to_geojson(doc)
    assert feature["type"] == "Feature" and feature["properties"] == {"name": "paper"}
    assert feature["geometry"]["type"] == "Polygon"
    field = field_from_spec(feature)
    expected = field_from_spec({"type": "Feature", "geometry": paper["geometry"]})
    assert field.name == "paper"
    assert field.origin == expected.origin
    assert field.boundary.equals_exact(expected.boundary, 1e-6)
    # the same field as the example with its own origin: same shape and area
    full = field_from_spec(paper)
    assert field.area == pytest.approx(full.area, abs=1e-3)
    assert field_from_kml(doc).boundary.equals_exact(field.boundary, 0)


@pytest.mark.parametrize(
    "ns",
    [KML22, "http://earth.google.com/kml/2.0", "http://earth.google.com/kml/2.1", None],
    ids=["kml2.2", "earth2.0", "earth2.1", "no-namespace"],
)
def test_any_namespace(ns: str | None) -> None:
    feature = kml_to_geojson(kml(placemark(polygon(coords(OUTER)), name="North"), ns=ns))
    assert feature["properties"]["name"] == "North"
    assert shape(feature["geometry"]).equals(shapely.Polygon(OUTER))


def test_prefixed_namespace_and_extension_elements() -> None:
    doc = (
        f'<kml:kml xmlns:kml="{KML22}" xmlns:gx="http://www.google.com/kml/ext/2.2">'
        "<kml:Document><kml:Placemark><gx:balloonVisibility>1</gx:balloonVisibility>"
        f"<kml:Polygon><kml:outerBoundaryIs><kml:LinearRing><kml:coordinates>{coords(OUTER)}"
        "</kml:coordinates></kml:LinearRing></kml:outerBoundaryIs></kml:Polygon>"
        "</kml:Placemark></kml:Document></kml:kml>"
    )
    assert shape(kml_to_geojson(doc)["geometry"]).equals(shapely.Polygon(OUTER))


def test_whitespace_forms_and_optional_altitude() -> None:
    text = "\n  " + coords(OUTER, sep="\t\n   ", alt=False) + "  \n"
    spaced = coords(OUTER).replace(",", " , ")  # sloppy writers: spaces around commas
    for c in (text, spaced):
        geom = kml_to_geojson(kml(placemark(polygon(c))))["geometry"]
        assert shape(geom).equals(shapely.Polygon(OUTER))
        assert all(len(p) == 2 for p in geom["coordinates"][0])  # altitude dropped


def test_rings_closed_and_rfc7946_winding() -> None:
    cw_outer = coords(OUTER[::-1])
    open_ring = " ".join(f"{lon},{lat}" for lon, lat in OUTER)  # not closed
    for c in (cw_outer, open_ring):
        ring = kml_to_geojson(kml(placemark(polygon(c))))["geometry"]["coordinates"][0]
        assert ring[0] == ring[-1] and len(ring) == 5
        assert LinearRing(ring).is_ccw


def test_hole_from_inner_boundary() -> None:
    feature = kml_to_geojson(kml(placemark(polygon(coords(OUTER), coords(POND)))))
    outer, hole = feature["geometry"]["coordinates"]
    assert LinearRing(outer).is_ccw and not LinearRing(hole).is_ccw
    assert shape(feature["geometry"]).equals(shapely.Polygon(OUTER, [POND]))
    field = field_from_spec(feature)
    solid = field_from_spec(kml_to_geojson(kml(placemark(polygon(coords(OUTER))))))
    assert len(field.holes) == 1 and field.origin == solid.origin
    assert field.area == pytest.approx(solid.area - field.holes[0].area)


def test_multigeometry_gives_multipolygon() -> None:
    geom = f"<MultiGeometry>{polygon(coords(OUTER), coords(POND))}{polygon(coords(EAST))}"
    geom += "<Point><coordinates>114.65,33.62,0</coordinates></Point></MultiGeometry>"
    feature = kml_to_geojson(kml(placemark(geom, name="Two parts")))
    assert feature["geometry"]["type"] == "MultiPolygon"
    assert feature["properties"]["name"] == "Two parts"
    assert shape(feature["geometry"]).equals(
        shapely.MultiPolygon([shapely.Polygon(OUTER, [POND]), shapely.Polygon(EAST)])
    )
    assert len(field_from_spec(feature).polygons) == 2


def test_several_placemarks_and_names() -> None:
    pin = placemark("<Point><coordinates>114.65,33.62</coordinates></Point>", name="Gate")
    two = kml(placemark(polygon(coords(OUTER)), "West"), pin, placemark(polygon(coords(EAST))))
    feature = kml_to_geojson(two)
    assert feature["geometry"]["type"] == "MultiPolygon"
    assert len(feature["geometry"]["coordinates"]) == 2
    assert feature["properties"]["name"] == "Farm"  # several placemarks: the Document's name
    one = kml(placemark(polygon(coords(OUTER)), "West"), doc_name="Farm")
    assert kml_to_geojson(one)["properties"]["name"] == "West"  # one placemark: its own name
    unnamed = kml(placemark(polygon(coords(OUTER))), placemark(polygon(coords(EAST)), "East"))
    assert kml_to_geojson(unnamed.replace("<name>Farm</name>", ""))["properties"]["name"] == "East"
    no_names = kml(placemark(polygon(coords(OUTER))), doc_name="")
    assert kml_to_geojson(no_names)["properties"]["name"] == ""
    bare = f'<Placemark xmlns="{KML22}"><name>Only</name>{polygon(coords(OUTER))}</Placemark>'
    assert kml_to_geojson(bare)["properties"]["name"] == "Only"


def test_bytes_and_encodings() -> None:
    doc = kml(placemark(polygon(coords(OUTER)), name="Château"))
    assert kml_to_geojson(doc.encode("utf-8"))["properties"]["name"] == "Château"
    latin = doc.replace("UTF-8", "ISO-8859-1").encode("latin-1")
    assert kml_to_geojson(latin)["properties"]["name"] == "Château"


# -- KMZ ----------------------------------------------------------------------------------------


def test_kmz_doc_kml() -> None:
    data = kmz({"files/icon.png": b"\x89PNG...", "doc.kml": SIMPLE})
    assert data.startswith(b"PK")
    assert kml_to_geojson(data) == kml_to_geojson(SIMPLE)


def test_kmz_first_kml_when_no_doc_kml() -> None:
    assert kml_to_geojson(kmz({"field.kml": SIMPLE}))["properties"]["name"] == "North"


def test_kmz_errors() -> None:
    e = field_error(kmz({"readme.txt": "no kml here"}))
    assert e.location == "kmz" and "doc.kml" in e.message
    e = field_error(b"PK\x03\x04 this is not really a zip")
    assert e.location == "kmz" and "zip" in e.message
    big = kmz({"doc.kml": b" " * (MAX_KML_BYTES + 1)})
    assert len(big) < 100_000  # a small archive that inflates past the limit
    e = field_error(big)
    assert e.location == "kmz" and "limit" in e.message


# -- errors -------------------------------------------------------------------------------------


def test_not_xml() -> None:
    e = field_error("this is not XML at all")
    assert e.location == "kml" and "not well-formed XML" in e.message
    e = field_error(SIMPLE[:-20])
    assert e.location == "kml" and "not well-formed XML" in e.message


def test_no_polygon() -> None:
    path = placemark("<LineString><coordinates>0,0 1,1</coordinates></LineString>", "Track")
    e = field_error(kml(path))
    assert e.location == "kml" and "no Polygon found" in e.message and "LineString" in e.message
    e = field_error(kml())
    assert e.location == "kml" and "no Polygon found in 0 Placemark" in e.message
    e = field_error('<gpx version="1.1"><trk/></gpx>')
    assert "no Polygon found" in e.message


@pytest.mark.parametrize("bad", ["abc", "1_000", "nan", "inf", "0x10", "1e", ""])
def test_coordinate_not_a_number(bad: str) -> None:
    text = coords(OUTER).replace("114.651,33.62,0", f"114.651,{bad},0")
    e = field_error(kml(placemark(polygon(text))))
    assert e.location == "kml: Placemark 1: outerBoundaryIs"
    assert "point 2" in e.message and "not a number" in e.message


def test_coordinate_tuple_shape_and_range() -> None:
    e = field_error(kml(placemark(polygon(coords(OUTER).replace(",0 ", ",0,7 ", 1)))))
    assert "point 1" in e.message and "'lon,lat' or 'lon,lat,alt'" in e.message
    swapped = " ".join(f"{lat},{lon}" for lon, lat in [*OUTER, OUTER[0]])
    e = field_error(kml(placemark(polygon(swapped))))
    assert "latitude 114.65 is outside [-90, 90]" in e.message
    e = field_error(kml(placemark(polygon("200,10 201,10 201,11 200,10"))))
    assert "longitude 200.0 is outside [-180, 180]" in e.message


@pytest.mark.parametrize(
    "text", ["114.65,33.62 114.651,33.62 114.65,33.62", "114.65,33.62", "1,1 1,1 1,1 1,1"]
)
def test_fewer_than_three_points(text: str) -> None:
    e = field_error(kml(placemark(polygon(text))))
    assert e.location == "kml: Placemark 1: outerBoundaryIs"
    assert "at least 3 distinct points" in e.message


def test_locations_name_placemark_polygon_and_ring() -> None:
    good = placemark(polygon(coords(OUTER)))
    pin = placemark("<Point><coordinates>114.65,33.62</coordinates></Point>")
    e = field_error(kml(good, pin, placemark(polygon("1,2 x,4 5,6"))))
    assert e.location == "kml: Placemark 3: outerBoundaryIs"  # counted over all Placemarks
    e = field_error(kml(placemark(polygon(coords(OUTER), coords(POND), "1,1 2,2"))))
    assert e.location == "kml: Placemark 1: innerBoundaryIs 2"
    multi = f"<MultiGeometry>{polygon(coords(OUTER))}{polygon('1,1 2,2')}</MultiGeometry>"
    e = field_error(kml(placemark(multi)))
    assert e.location == "kml: Placemark 1: Polygon 2: outerBoundaryIs"


def test_structural_errors() -> None:
    no_outer = "<Polygon><innerBoundaryIs/></Polygon>"
    e = field_error(kml(placemark(no_outer)))
    assert e.location == "kml: Placemark 1: outerBoundaryIs" and "found 0" in e.message
    empty = "<Polygon><outerBoundaryIs><LinearRing><coordinates> </coordinates></LinearRing>"
    e = field_error(kml(placemark(empty + "</outerBoundaryIs></Polygon>")))
    assert "no coordinates" in e.message
    e = field_error(kml(placemark("<Polygon><outerBoundaryIs/></Polygon>")))
    assert "one LinearRing, found 0" in e.message


BILLION_LAUGHS = """<?xml version="1.0"?>
<!DOCTYPE kml [
  <!ENTITY lol "lol">
  <!ENTITY lol2 "&lol;&lol;&lol;&lol;&lol;&lol;&lol;&lol;&lol;&lol;">
  <!ENTITY lol3 "&lol2;&lol2;&lol2;&lol2;&lol2;&lol2;&lol2;&lol2;&lol2;&lol2;">
]>
<kml><Document><name>&lol3;</name></Document></kml>"""

XXE = """<?xml version="1.0"?>
<!DOCTYPE kml [<!ENTITY xxe SYSTEM "file:///etc/passwd">]>
<kml><Document><name>&xxe;</name></Document></kml>"""


@pytest.mark.parametrize("doc", [BILLION_LAUGHS, XXE], ids=["billion-laughs", "xxe"])
def test_entity_declarations_refused(doc: str) -> None:
    for data in (doc, doc.encode()):
        e = field_error(data)
        assert e.location == "kml" and "entity declarations are not allowed" in e.message


def test_size_and_type_limits() -> None:
    e = field_error(SIMPLE + " " * MAX_KML_BYTES)
    assert e.location == "kml" and "limit" in e.message
    with pytest.raises(FieldError, match="expected KML text or bytes"):
        kml_to_geojson(123)  # type: ignore[arg-type]


# -- field_from_kml: the field parser's findings at their KML place -----------------------------


def test_field_from_kml_maps_geometry_errors() -> None:
    bowtie = [(114.650, 33.620), (114.651, 33.6208), (114.651, 33.620), (114.650, 33.6208)]
    with pytest.raises(FieldError, match="edges cross") as e:
        field_from_kml(kml(placemark(polygon(coords(bowtie)))))
    assert e.value.location == "kml: Placemark 1: outerBoundaryIs"

    outside = [(114.66, 33.63), (114.661, 33.63), (114.661, 33.631)]
    with pytest.raises(FieldError, match="outside the field") as e:
        field_from_kml(kml(placemark(polygon(coords(OUTER), coords(POND), coords(outside)))))
    assert e.value.location == "kml: Placemark 1: innerBoundaryIs 2"

    overlap = [(114.6505, 33.620), (114.6515, 33.620), (114.6515, 33.6208), (114.6505, 33.6208)]
    doc = kml(placemark(polygon(coords(OUTER))), placemark(polygon(coords(overlap))))
    with pytest.raises(FieldError, match="overlap") as e:
        field_from_kml(doc)
    assert e.value.location.startswith("kml: Placemark")

    with pytest.raises(FieldError, match="exceeds the cap") as e:
        field_from_kml(SIMPLE, max_area_m2=100.0)
    assert e.value.location == "kml"


def test_field_from_kml_ok() -> None:
    field = field_from_kml(kmz({"doc.kml": kml(placemark(polygon(coords(OUTER), coords(POND))))}))
    assert field.name == "Farm"  # an unnamed Placemark: the Document's name
    assert len(field.holes) == 1 and field.origin == (114.65, 33.62)
