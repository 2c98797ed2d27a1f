"""Run the test suite (or some tests) again and again; one line per run: wall time, load, result.

    python tools/suite_soak.py --runs 10                       # README's command, ten times
    python tools/suite_soak.py --runs 20 -- -n 2 "tests/test_runtime_plant.py::test_cli_signals_close_the_logs"

What issue 13 asks ("green ten times in a row") takes hours on a 2-core machine, so it is a tool and
not a test.  Wall times on a shared machine mean little without the load: each line gives the 1-minute
load average before and after the run, and the ids of the tests that failed or errored; at the end, the
wall-time range and how often each test failed.  It stops at the first failed run unless --keep-going.
Exit status 0 when every run passed.  Each failed run's output is kept in --out (default: a new
temporary folder).
"""

from __future__ import annotations

import argparse
import os
import re
import subprocess
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
README_ARGS = ["-q", "-n", "2", "--dist", "loadgroup"]
"""README's test command: .venv/bin/python -m pytest -q -n 2 --dist loadgroup."""


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--runs", type=int, default=10, help="how many runs (default 10)")
    p.add_argument("--out", help="folder for the output of each run (default: a new temporary folder)")
    p.add_argument("--keep-going", action="store_true", help="do not stop at the first failed run")
    p.add_argument("pytest_args", nargs="*", help="after --: pytest's arguments (default: README's)")
    args = p.parse_args(argv)
    if args.runs < 1:
        p.error("--runs must be >= 1")
    out = Path(args.out) if args.out else Path(tempfile.mkdtemp(prefix="suite-soak-"))
    out.mkdir(parents=True, exist_ok=True)
    cmd = [sys.executable, "-m", "pytest", *(args.pytest_args or README_ARGS)]
    print("command:", " ".join(cmd), "| output in", out, flush=True)
    failed, walls, by_test = 0, [], {}
    for k in range(1, args.runs + 1):
        load0 = os.getloadavg()[0]
        t0 = time.monotonic()
        log = out / f"run{k:02d}.txt"
        with open(log, "w") as f:
            r = subprocess.run(cmd, cwd=ROOT, stdout=f, stderr=subprocess.STDOUT, stdin=subprocess.DEVNULL)
        wall = time.monotonic() - t0
        walls.append(wall)
        text = log.read_text()
        lines = [x for x in text.splitlines() if x.strip()]
        bad = failed_tests(text)
        print(f"run {k}: {wall:7.1f} s wall, load {load0:.2f} -> {os.getloadavg()[0]:.2f}, exit {r.returncode}: "
              f"{lines[-1] if lines else '(no output)'}", flush=True)
        for test in bad:
            by_test.setdefault(test, []).append(k)
            print(f"    {test}", flush=True)
        if r.returncode != 0:
            failed += 1
            print(f"    output: {log}", flush=True)
            if not args.keep_going:
                break
        else:
            log.unlink()  # kept only for the runs that failed
    runs = len(walls)
    print(f"{runs - failed} of {runs} run(s) passed; wall time min {min(walls):.1f} s, mean "
          f"{sum(walls) / runs:.1f} s, max {max(walls):.1f} s", flush=True)
    for test, ks in sorted(by_test.items(), key=lambda kv: -len(kv[1])):
        print(f"  failed in {len(ks)} of {runs} run(s) (runs {', '.join(map(str, ks))}): {test}", flush=True)
    return 1 if failed else 0


def failed_tests(text: str) -> list[str]:
    """The test ids of pytest's short summary lines ``FAILED id - why`` and ``ERROR id - why`` (with -ra,
    which pyproject's addopts sets)."""
    out = []
    for line in text.splitlines():
        m = re.match(r"(FAILED|ERROR) (tests/\S+)", line)
        if m:
            out.append(f"{m.group(1)} {m.group(2)}")
    return out


if __name__ == "__main__":
    sys.exit(main())
