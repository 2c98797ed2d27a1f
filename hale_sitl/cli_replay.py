"""``hale-sitl replay FILE... [--out DIR] [--json] [--junit FILE] [--jobs N]``: disturbance scenarios.

Every file is read and checked first: a wrong key or value stops the command
with one line (``FILE: KEY: why``) and exit 2 before anything runs.  Each
scenario then flies in lockstep as fast as the loop goes (the plant in a
worker process, the autopilot a subprocess on the HIL link), ``--jobs N`` at
a time.  Into ``DIR/<scenario>/`` (default ``replay/``): the tlogs, the truth
log, ``summary.json`` (each criterion measured and judged, seed, versions),
PNG plots.  One line per scenario on stderr as it ends; at the end a table
(or with ``--json`` one JSON document: ``{"scenarios": [summary, ...],
"passed", "as_expected", "wall_time_s"}``) on stdout.  ``--junit FILE``
writes JUnit XML (one testcase per scenario).

Exit status: 0 when every scenario ended as its file expects (``criteria.expect``,
default "pass": all criteria met), 1 otherwise, 2 for a bad file or option.
Docs: docs/scenarios.md.
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from pathlib import Path


def add_subcommands(subparsers) -> argparse.ArgumentParser:
    p = subparsers.add_parser("replay", help="replay disturbance scenarios (TOML) in lockstep and judge them",
                              description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("files", nargs="+", metavar="FILE", help="scenario files (TOML, docs/scenarios.md)")
    p.add_argument("--out", default="replay", metavar="DIR", help="output folder (replay)")
    p.add_argument("--json", action="store_true", help="print one JSON document instead of a table")
    p.add_argument("--junit", metavar="FILE", help="write JUnit XML here")
    p.add_argument("--jobs", type=int, default=1, metavar="N", help="scenarios in parallel (1)")
    p.set_defaults(func=run_replay)
    return p


def run_replay(args) -> int:
    from .scenario.replay import junit_xml, replay_many
    from .scenario.spec import ScenarioError, load_scenario

    if args.jobs < 1:
        print("hale-sitl replay: error: --jobs must be >= 1", file=sys.stderr)
        return 2
    try:
        for f in args.files:
            load_scenario(f)
    except ScenarioError as e:
        print(f"hale-sitl replay: error: {e}", file=sys.stderr)
        return 2
    out = Path(args.out)
    try:
        out.mkdir(parents=True, exist_ok=True)
    except OSError as e:
        print(f"hale-sitl replay: error: --out {out}: {e.strerror or e}", file=sys.stderr)
        return 2
    wall0 = time.monotonic()

    def progress(i, n, s):
        verdict = "PASS" if s["passed"] else "FAIL"
        note = "" if s["as_expected"] else "  (NOT AS EXPECTED)"
        wall = s.get("wall_time_s")
        print(f"[{i + 1}/{n}] {s['scenario']}: {verdict}, expected {s['expect']}{note}"
              f"{f' ({wall:.1f} s wall)' if wall else ''} {s['outcome'] if s['outcome'] != 'completed' else ''}",
              file=sys.stderr, flush=True)

    try:
        summaries = replay_many(args.files, out, jobs=args.jobs, progress=progress)
    except ScenarioError as e:
        print(f"hale-sitl replay: error: {e}", file=sys.stderr)
        return 2
    wall = time.monotonic() - wall0
    ok = all(s["as_expected"] for s in summaries)
    if args.junit:
        Path(args.junit).write_text(junit_xml(summaries))
    if args.json:
        json.dump({"scenarios": summaries, "passed": all(s["passed"] for s in summaries), "as_expected": ok,
                   "wall_time_s": round(wall, 3)}, sys.stdout, indent=1)
        sys.stdout.write("\n")
    else:
        print(f"{'scenario':34s} {'result':6s} {'expect':6s} {'sim s':>7s} {'wall s':>7s}  failing criteria")
        for s in summaries:
            failing = ", ".join(f"{c['name']}={c['measured']:.3g}>{c['bound']:g}" if c["measured"] is not None
                                else f"{c['name']}=inf" for c in s.get("criteria", []) if not c["passed"])
            print(f"{s['scenario']:34s} {'pass' if s['passed'] else 'FAIL':6s} {s['expect']:6s} "
                  f"{(s.get('sim_time_s') or 0):7.1f} {(s.get('wall_time_s') or 0):7.1f}  "
                  f"{failing or s.get('detail', '')}")
        print(f"{len(summaries)} scenarios, {sum(not s['as_expected'] for s in summaries)} not as expected, "
              f"{wall:.1f} s wall (--jobs {args.jobs})")
    return 0 if ok else 1
