"""Run every benchmark in bench/ and collect their figures into bench/RESULTS.md.

Each script prints a human table and, last, ``RESULT {json}``; this runner keeps both: the
tables verbatim, and the machine the figures were measured on (cores, CPU, Python).
"""

from __future__ import annotations

import json
import os
import platform
import subprocess
import sys
import time
from pathlib import Path

HERE = Path(__file__).resolve().parent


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


def main() -> int:
    scripts = sorted(p for p in HERE.glob("*.py") if p.name != "run_all.py")
    sections, failed = [], []
    for script in scripts:
        print(f"== {script.name}", flush=True)
        t0 = time.perf_counter()
        proc = subprocess.run(
            [sys.executable, str(script)], capture_output=True, text=True, cwd=HERE.parent
        )
        took = time.perf_counter() - t0
        lines = proc.stdout.splitlines()
        table = [ln for ln in lines if not ln.startswith("RESULT ")]
        print("\n".join(table))
        if proc.returncode != 0:
            failed.append(script.name)
            print(proc.stderr, file=sys.stderr)
        results = [json.loads(ln[7:]) for ln in lines if ln.startswith("RESULT ")]
        sections.append((script.name, table, results, took, proc.returncode))
    out = [
        "# Benchmark results",
        "",
        f"Measured on {machine()}, {time.strftime('%Y-%m-%d', time.gmtime())}, by `make bench`.",
        "Every figure is printed beside its baseline measured in the same run.",
        "",
    ]
    for name, table, _results, took, rc in sections:
        status = "" if rc == 0 else f" — FAILED (exit {rc})"
        out += [f"## {name} ({took:.0f} s){status}", "", "```", *table, "```", ""]
    (HERE / "RESULTS.md").write_text("\n".join(out))
    print(f"wrote {HERE / 'RESULTS.md'}")
    return 1 if failed else 0


if __name__ == "__main__":
    sys.exit(main())
