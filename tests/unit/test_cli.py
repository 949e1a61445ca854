"""`gcs plan` as a user runs it: files written, bad input refused with a clear message."""

import json
from pathlib import Path

from gcs.cli import main
from gcs.planning.plan import Plan

EXAMPLES = Path(__file__).resolve().parents[2] / "examples"


def test_plan_writes_plan_picture_and_schema(tmp_path: Path, capsys) -> None:
    out, svg, schema = tmp_path / "plan.json", tmp_path / "plan.svg", tmp_path / "schema.json"
    rc = main(
        [
            "plan",
            str(EXAMPLES / "paper_field.geojson"),
            "--drones",
            "3",
            "--out",
            str(out),
            "--svg",
            str(svg),
            "--schema",
            str(schema),
        ]
    )
    assert rc == 0
    plan = Plan.model_validate_json(out.read_text())
    assert len(plan.drones) == 3
    assert plan.metrics.predicted_missed_pct is not None
    assert svg.read_text().lstrip().startswith("<?xml")
    assert json.loads(schema.read_text())["title"] == "Plan"
    assert "planned" in capsys.readouterr().out


def test_bad_field_is_refused_with_its_location(tmp_path: Path, capsys) -> None:
    bad = tmp_path / "bad.json"
    bad.write_text(
        json.dumps({"local": {"origin": {"lon": 8, "lat": 47}, "exterior": [[0, 0], [10, 10]]}})
    )
    out = tmp_path / "plan.json"
    assert main(["plan", str(bad), "--out", str(out)]) == 2
    err = capsys.readouterr().err
    assert "local.exterior" in err and "at least 3" in err
    assert not out.exists()  # nothing half-written


def test_missing_file_and_bad_parameters_are_refused(tmp_path: Path, capsys) -> None:
    assert main(["plan", str(tmp_path / "nope.json")]) == 2
    assert "nope.json" in capsys.readouterr().err
    field = str(EXAMPLES / "paper_field.json")
    assert main(["plan", field, "--drones", "0", "--out", str(tmp_path / "p.json")]) == 2
    assert "drones" in capsys.readouterr().err
