"""Run every benchmark in bench/ and collect their figures into bench/RESULTS.md.

Each script prints a human table and, last, ``RESULT {json}``; this runner keeps both: the
tables verbatim, and the machine the figures were measured on (cores, CPU, Python, load).
At the top of RESULTS.md it writes one summary table, a row per headline figure — figure |
ours | baseline (same run) | paper | goal | met? — built from the scripts' RESULT json; a
script that failed, timed out or changed its keys gives a row that says so instead.

Each script runs with a timeout (``--timeout``, 300 s) so that ``make bench`` is bounded.
Scripts that fly real PX4 (:data:`PX4_SCRIPTS`: ``px4_vs_sim`` half an hour, ``px4_paper``
over an hour, PX4 SITL needed) run only when named in ``--only``, with an hour's timeout
(``px4_paper`` three: :data:`PX4_TIMEOUTS_S`). A script not run this time keeps its table from
the report it replaces, marked with the date it was measured.
Usage: ``python bench/run_all.py [--only spray_coverage ingest] [--timeout 300] [--out FILE]``.
"""

from __future__ import annotations

import argparse
import json
import math
import os
import platform
import re
import subprocess
import sys
import time
from collections.abc import Callable
from pathlib import Path
from typing import Any

HERE = Path(__file__).resolve().parent

Row = tuple[str, str, str, str, str, str]  # figure, ours, baseline, paper, goal, met?


def machine() -> str:
    cpu = platform.processor() or ""
    try:
        for line in Path("/proc/cpuinfo").read_text().splitlines():
            if line.startswith("model name"):
                cpu = line.split(":", 1)[1].strip()
                break
    except OSError:
        pass
    return f"{os.cpu_count()} cores, {cpu or 'unknown CPU'}, Python {platform.python_version()}"


def load() -> str:
    try:
        return " / ".join(f"{x:.2f}" for x in os.getloadavg())
    except OSError:
        return "unknown"


# -- summary rows ------------------------------------------------------------------------------


def _met(ok: bool | None) -> str:
    return "—" if ok is None else ("yes" if ok else "**no**")


def _num(x: Any, fmt: str, unit: str = "") -> str:
    if x is None or (isinstance(x, float) and not math.isfinite(x)):
        return "—"
    return f"{format(x, fmt)}{unit}"


def rows_plan(r: dict) -> list[Row]:
    row = next(x for x in r["rows"] if x["field"] == "paper_field")
    apf, astar = row.get("apf_s"), row["astar_s"]
    if apf is None:
        return [
            (
                "planning time, paper field, 5 drones",
                f"failed: {row.get('apf_error', '?')}",
                f"A* {astar * 1e3:.0f} ms",
                "APF 1200 ms, A* 2100 ms",
                "≤ 50 ms and ≥ 10× faster than A*",
                _met(False),
            )
        ]
    ratio = astar / apf
    return [
        (
            "planning time, paper field, 5 drones",
            f"APF {apf * 1e3:.0f} ms",
            f"A* {astar * 1e3:.0f} ms (A*/APF {ratio:.1f}×)",
            "APF 1200 ms, A* 2100 ms (1.75×)",
            "≤ 50 ms and ≥ 10×",
            _met(apf <= 0.05 and ratio >= 10),
        )
    ]


def rows_tracking(r: dict) -> list[Row]:
    smc, pid = r["rows"]["SMC tuned, mass ff"], r["rows"]["PID tuned, mass ff"]
    goal = r.get("goal_smc_max_m", 0.05)
    paper = r.get("paper", {})
    psmc, pada = paper.get("smc_sim_max_m", 0.12), paper.get("adaptive_sim_max_m", 1.89)
    out = []
    figures = (
        ("max tracking error", "max_tracking_error_m"),
        ("max path deviation", "max_path_deviation_m"),
    )
    for what, key in figures:
        ok = None
        if key == "max_tracking_error_m":
            ok = bool(smc[key] <= goal and not smc["diverged"])
        out.append(
            (
                f"{what}, SMC vs PID (closed loop, field air)",
                f"SMC {smc[key]:.3f} m" + (" (diverged)" if smc["diverged"] else ""),
                f"PID {pid[key]:.3f} m",
                f"SMC {psmc} m (adaptive {pada} m)",
                f"≤ {goal} m" if ok is not None else "—",
                _met(ok),
            )
        )
    return out


def _cov(row: dict | None) -> str:
    if row is None:
        return "—"
    return (
        f"missed {_num(row.get('missed_pct'), '.2f', ' %')}, "
        f"over {_num(row.get('over_sprayed_pct'), '.2f', ' %')}, "
        f"dev {_num(row.get('max_deviation_m'), '.3f', ' m')}, "
        f"{_num(row.get('operation_time_s'), '.0f', ' s')}"
    )


def rows_coverage(r: dict) -> list[Row]:
    by = {x["row"]: x for x in r["rows"]}
    p = r.get("paper", {})
    paper = (
        f"missed {p.get('missed_pct')} %, over {p.get('over_sprayed_pct')} %, "
        f"dev {p.get('max_deviation_m')} m (sim {p.get('max_deviation_sim_m')} m), "
        f"{p.get('operation_time_s'):.0f} s"
    )
    exact = by.get("plan as flown exactly (live, 0.1 m)")
    predicted = by.get("predicted (planner, 0.25 m)")
    out: list[Row] = [
        (
            "coverage, closed loop SMC (paper field)",
            _cov(by.get("closed loop, SMC")),
            "plan flown exactly: " + _cov(exact),
            paper,
            "—",
            "—",
        )
    ]
    flown = by.get("flown gcs.sim, reported pump")
    fc = r.get("flown_config", {})
    ours = f"failed: {r.get('flown_error')}" if flown is None else _cov(flown)
    if flown is not None and flown.get("valid") is False:
        ours = (
            f"INVALID (simulator ran at {_num(fc.get('speedup_achieved'), '.1f', '×')} of "
            f"{_num(fc.get('speedup'), 'g', '×')}: host overloaded): {ours}"
        )
    out.append(
        (
            f"coverage, flown gcs.sim mission at {_num(fc.get('speedup'), 'g', '×')} (paper field)",
            ours,
            "planner's prediction: " + _cov(predicted),
            paper,
            "—",
            "—",
        )
    )
    return out


def rows_dispatch(r: dict) -> list[Row]:
    goal = r.get("goal_p99_jitter_ms", 5.0)
    out = []
    for d in r["dispatch"]:
        j = d["jitter_ms"]
        out.append(
            (
                f"setpoint jitter p99, {d['backend']} (5 × 50 Hz)",
                f"{j[1]:.2f} ms (max {j[2]:.2f})",
                f"p50 {j[0]:.2f} ms; rate {d['rate_hz_min']:.2f} Hz of 50",
                "—",
                f"p99 ≤ {goal:g} ms, no rate shortfall",
                _met(d.get("goal_met")),
            )
        )
    return out


def rows_ingest(r: dict) -> list[Row]:
    out = []
    for x in r["rows"]:
        t = x["trimmed"]
        px4 = x.get("px4_defaults")
        extra = ""
        if px4:
            extra = (
                f"; PX4 defaults {px4['received_msg_s']:.0f} of {px4['offered_msg_s']:.0f} "
                f"(asked {px4['asked_msg_s']:.0f})"
            )
        out.append(
            (
                f"telemetry ingest, {x['vehicles']} vehicles",
                f"{t['received_msg_s']:.0f} msg/s received ({t['share_received']:.1%}), "
                f"CPU {t['cpu_pct']:.0f} %, p99 age {t['fresh_p99_ms']:.0f} ms",
                f"{t['offered_msg_s']:.0f} msg/s offered (asked {t['asked_msg_s']:.0f}){extra}",
                "—",
                "—",
                "—",
            )
        )
    for n, e in r.get("errors", {}).items():
        out.append((f"telemetry ingest, {n} vehicles", f"failed: {e}", "—", "—", "—", "—"))
    rows = r["rows"]
    if len(rows) > 1:
        a, b = rows[0], rows[-1]
        span = math.log(b["vehicles"] / a["vehicles"])
        k_off = math.log(b["trimmed"]["offered_msg_s"] / a["trimmed"]["offered_msg_s"]) / span
        per = ", ".join(
            f"{x['vehicles']}: {x['trimmed']['cpu_pct'] / x['vehicles']:.2f} %" for x in rows
        )
        out.append(
            (
                "ingest cost growth with fleet size",
                f"CPU ∝ N^{r['growth']['cpu_exponent']:.2f}; per vehicle {per}",
                f"messages offered ∝ N^{k_off:.2f}",
                "—",
                "—",
                "—",
            )
        )
    return out


def rows_scaling(r: dict) -> list[Row]:
    g = r["growth"]
    big = r["area"][-1]
    out = [
        (
            f"plan time growth with field area ({r['area'][0]['hectares']:g}–"
            f"{big['hectares']:g} ha, {r.get('density_per_ha', '?')} obstacles/ha)",
            f"APF ∝ area^{g['apf_vs_area']:.2f} ({_num(big.get('apf_s'), '.1f', ' s')} at "
            f"{big['hectares']:g} ha)",
            f"A* ∝ area^{g['astar_vs_area']:.2f} ({big['astar_s']:.1f} s)",
            "—",
            "—",
            "—",
        )
    ]
    f0, f1 = r["fleet"][0], r["fleet"][-1]
    out.append(
        (
            f"plan time growth with fleet size ({f0['drones']}–{f1['drones']} drones, paper field)",
            f"APF ∝ drones^{g['apf_vs_drones']:.2f}",
            f"A* ∝ drones^{g['astar_vs_drones']:.2f}",
            "—",
            "—",
            "—",
        )
    )
    return out


def rows_dose(r: dict) -> list[Row]:
    by = {x["row"]: x for x in r["rows"]}
    out = []
    for flown, base in (
        ("closed loop SMC, speed-scaled", "closed loop SMC, constant pump"),
        ("with re-fly legs, flown exactly, speed-scaled", "plan flown exactly, speed-scaled"),
    ):
        a, b = by[flown], by[base]
        out.append(
            (
                f"dose within ±10 % of {r['rate_l_ha']:g} l/ha, {flown} (paper field)",
                f"{a['within_10pct']:.1f} % (under {a['under_pct']:.1f}, over "
                f"{a['over_dosed_pct']:.1f}; missed {a['missed_pct']:.2f} %)",
                f"{base}: {b['within_10pct']:.1f} % (under {b['under_pct']:.1f}, over "
                f"{b['over_dosed_pct']:.1f}; missed {b['missed_pct']:.2f} %)",
                "—",
                "—",
                "—",
            )
        )
    runtime = [x for x in r["rows"] if x["row"].startswith("closed loop SMC, run-time re-fly")]
    if runtime:
        a, b = runtime[0], by["closed loop SMC, speed-scaled"]
        out.append(
            (
                f"{a['row']} (paper field): missed / over-sprayed, dose within ±10 %, time",
                f"{a['missed_pct']:.2f} % / {a['over_sprayed_pct']:.2f} %, "
                f"{a['within_10pct']:.1f} %, {a['spray_phase_s']:.0f} s",
                f"before re-fly: {b['missed_pct']:.2f} % / {b['over_sprayed_pct']:.2f} %, "
                f"{b['within_10pct']:.1f} %, {b['spray_phase_s']:.0f} s",
                "0.34 % / 0.31 %, 239 s",
                "—",
                "spray phase only",
            )
        )
    for x in r.get("sorties", []):
        out.append(
            (
                f"operation time with refill stops, {x['row']} (paper field)",
                f"{x['operation_time_s']:.0f} s ({x['refill_stops']} refill stops)",
                f"no tank limit: {x['without_refills_s']:.0f} s",
                "239 s",
                "—",
                "—",
            )
        )
    return out


BUILDERS: dict[str, tuple[str, Callable[[dict], list[Row]]]] = {
    "plan.py": ("planning time", rows_plan),
    "tracking.py": ("tracking", rows_tracking),
    "spray_coverage.py": ("coverage", rows_coverage),
    "dose.py": ("dose", rows_dose),
    "dispatch.py": ("setpoint jitter", rows_dispatch),
    "ingest.py": ("telemetry ingest", rows_ingest),
    "scaling.py": ("plan-time growth", rows_scaling),
}


def summary(sections: dict[str, tuple[list[dict], int, str]]) -> list[str]:
    """The markdown summary table (see the module docstring)."""
    out = [
        "| figure | ours | baseline (same run) | paper | goal | met? |",
        "|---|---|---|---|---|---|",
    ]
    for name, (what, build) in BUILDERS.items():
        results, rc, status = sections.get(name, ([], -1, "not run"))
        rows: list[Row]
        if not results:
            rows = [(what, f"{name} {status or 'failed'}: no RESULT", "—", "—", "—", "—")]
        else:
            try:
                rows = build(results[-1])
            except (KeyError, TypeError, IndexError, ValueError, ZeroDivisionError, StopIteration):
                rows = [(what, f"failed: {name} RESULT has unexpected keys", "—", "—", "—", "—")]
            if rc != 0:
                rows = [(f"{r[0]} ({name} exited {rc})", *r[1:]) for r in rows]
        out += ["| " + " | ".join(c.replace("|", "/") for c in r) + " |" for r in rows]
    return out


PX4_SCRIPTS = {"px4_vs_sim.py", "px4_paper.py"}
PX4_TIMEOUT_S = 3600.0
PX4_TIMEOUTS_S = {"px4_paper.py": 3 * 3600.0}  # three fields, two of them refilled on the way


def timeout_of(name: str, default: float) -> float:
    """The timeout of a script [s]: a PX4 script's own (an hour unless listed), else ``default``."""
    if name not in PX4_SCRIPTS:
        return default
    return PX4_TIMEOUTS_S.get(name, PX4_TIMEOUT_S)


def earlier_sections(report: Path) -> dict[str, list[str]]:
    """Each script's block (``## name.py …`` to the next heading) of an earlier report, with
    the date it was measured on its heading."""
    if not report.is_file():
        return {}
    lines = report.read_text().splitlines()
    measured = next((ln for ln in lines if ln.startswith("Measured on ")), "")
    found = re.search(r"\d{4}-\d{2}-\d{2}", measured)
    date = found.group(0) if found else "an earlier run"
    out: dict[str, list[str]] = {}
    name = None
    for ln in lines:
        if ln.startswith("## ") and ".py" in ln:
            name = ln[3:].split(" ", 1)[0]
            kept = "" if "(kept from" in ln else f" (kept from {date})"
            out[name] = [ln + kept]
        elif ln.startswith("## "):
            name = None
        elif name is not None:
            out[name].append(ln)
    return out


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--only", nargs="*", help="script names without .py (default: all)")
    ap.add_argument("--timeout", type=float, default=300.0, help="s per script")
    ap.add_argument("--out", type=Path, default=HERE / "RESULTS.md", help="report to write")
    args = ap.parse_args(argv)
    scripts = sorted(p for p in HERE.glob("*.py") if p.name != "run_all.py")
    if args.only:
        scripts = [p for p in scripts if p.stem in args.only]
    else:
        scripts = [p for p in scripts if p.name not in PX4_SCRIPTS]
    earlier = earlier_sections(args.out)
    load_start, t_start = load(), time.perf_counter()
    sections: dict[str, tuple[list[dict], int, str]] = {}
    blocks, failed = [], []
    for script in scripts:
        print(f"== {script.name}", flush=True)
        t0 = time.perf_counter()
        status = ""
        timeout = timeout_of(script.name, args.timeout)
        try:
            proc = subprocess.run(
                [sys.executable, str(script)],
                capture_output=True,
                text=True,
                cwd=HERE.parent,
                timeout=timeout,
            )
            stdout, stderr, rc = proc.stdout, proc.stderr, proc.returncode
        except subprocess.TimeoutExpired as exc:
            out = exc.stdout or ""
            stdout = out.decode() if isinstance(out, bytes) else out
            err = exc.stderr or ""
            stderr = err.decode() if isinstance(err, bytes) else err
            rc, status = -1, f"timed out after {timeout:.0f} s"
        took = time.perf_counter() - t0
        lines = stdout.splitlines()
        table = [ln for ln in lines if not ln.startswith("RESULT ")]
        print("\n".join(table))
        if rc != 0:
            failed.append(script.name)
            print(stderr, file=sys.stderr)
            status = status or f"FAILED (exit {rc})"
        results = []
        for ln in lines:
            if ln.startswith("RESULT "):
                try:
                    results.append(json.loads(ln[7:]))
                except json.JSONDecodeError:
                    status = status or "printed a RESULT that is not JSON"
        sections[script.name] = (results, rc, status)
        blocks.append((script.name, table, took, status))
    total = time.perf_counter() - t_start
    out = [
        "# Benchmark results",
        "",
        f"Measured on {machine()}, {time.strftime('%Y-%m-%d', time.gmtime())}, by `make bench` "
        f"({total / 60:.1f} min; load average 1/5/15 min at the start {load_start}, at the end "
        f"{load()}).",
        "Every figure is printed beside its baseline measured in the same run.",
        "",
        "## Summary",
        "",
        *summary(sections),
        "",
        "Per-script tables follow; each script's module docstring says what it measures and how.",
        "",
    ]
    for name, table, took, status in blocks:
        suffix = f" — {status}" if status else ""
        out += [f"## {name} ({took:.0f} s){suffix}", "", "```", *table, "```", ""]
    ran = {name for name, *_ in blocks}
    for name, block in earlier.items():
        if name not in ran:
            out += block if block[-1] == "" else [*block, ""]
    args.out.write_text("\n".join(out))
    print("\n".join(summary(sections)))
    print(f"wrote {args.out}")
    return 1 if failed else 0


if __name__ == "__main__":
    sys.exit(main())
