"""bench/run_all.py keeps the tables of scripts it did not run (the PX4 benches run only when
asked): each block comes back whole, marked with the date it was measured, once."""

from __future__ import annotations

import importlib.util
from pathlib import Path

SPEC = importlib.util.spec_from_file_location(
    "run_all", Path(__file__).resolve().parents[2] / "bench" / "run_all.py"
)
assert SPEC is not None and SPEC.loader is not None
run_all = importlib.util.module_from_spec(SPEC)
SPEC.loader.exec_module(run_all)

REPORT = """# Benchmark results

Measured on 2 cores, Some CPU, Python 3.11.7, 2026-12-24, by `make bench` (9.4 min; load \
average 1/5/15 min at the start 0.82 / 1.48 / 3.66, at the end 3.39 / 2.86 / 3.35).

## Summary

| figure | ours |
|---|---|

## plan.py (3 s)

```
plan table
```

## px4_vs_sim.py (1800 s)

```
px4 table
```
"""


def test_earlier_blocks_are_kept_whole_with_their_date(tmp_path: Path) -> None:
    report = tmp_path / "RESULTS.md"
    report.write_text(REPORT)
    got = run_all.earlier_sections(report)
    assert set(got) == {"plan.py", "px4_vs_sim.py"}
    assert got["px4_vs_sim.py"] == [
        "## px4_vs_sim.py (1800 s) (kept from 2026-12-24)", "", "```", "px4 table", "```"
    ]  # fmt: skip
    # kept twice: marked once
    report.write_text("Measured on a, b, 2026-12-25, c\n" + "\n".join(got["px4_vs_sim.py"]))
    again = run_all.earlier_sections(report)
    assert again["px4_vs_sim.py"][0] == "## px4_vs_sim.py (1800 s) (kept from 2026-12-24)"
    assert run_all.earlier_sections(tmp_path / "none.md") == {}
    assert "px4_vs_sim.py" in run_all.PX4_SCRIPTS
