#!/usr/bin/env python3
"""A scenario replayed with the wall clock let into the lockstep on purpose, to check that it does not
change the flight (not a test: it takes a minute or more a run).

``--resend``: the plant's lockstep timeout at 3 ms instead of 0.5 s, so it sends a period again
whenever the autopilot's answer takes longer (the autopilot answers it twice).  ``--stall``: the plant
sleeps 0.7 s before three steps, so the bundled autopilot's sensor-loss failsafe (0.5 s) fires and sends
its trim.  Prints the outcome, the truth digest (compare it with a run without the options) and the
link-fault counters.  Under load these happen on their own (docs/scenarios.md ``[link]``, stale answers).

Usage: ``PYTHONPATH=TREE python tools/replay_under_stress.py SCENARIO.toml OUT [--duration S]
[--resend] [--stall]``.
"""

from __future__ import annotations

import argparse
import re
import sys
import time
from pathlib import Path

STALL_STEPS = (400, 900, 1400)
STALL_S = 0.7


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("scenario", type=Path)
    ap.add_argument("out", type=Path)
    ap.add_argument("--duration", type=float, default=8.0, help="simulated seconds (the file's duration replaced)")
    ap.add_argument("--resend", action="store_true")
    ap.add_argument("--stall", action="store_true")
    args = ap.parse_args(argv)
    from hale_sitl.runtime import loop as loop_mod, plant as plant_mod
    from hale_sitl.scenario.replay import replay_scenario

    if args.resend:
        init = loop_mod.RunLoop.__init__

        def short_timeout(self, *a, **k):
            k["lockstep_timeout_s"] = 0.003
            init(self, *a, **k)

        loop_mod.RunLoop.__init__ = short_timeout
    if args.stall:
        step = plant_mod.Plant.step

        def stalling_step(self, *a, **k):
            if self.step_index in STALL_STEPS:
                time.sleep(STALL_S)
            return step(self, *a, **k)

        plant_mod.Plant.step = stalling_step
    doc = re.sub(r"(?m)^duration_s = .*$", f"duration_s = {args.duration!r}", args.scenario.read_text(), count=1)
    doc = re.sub(r'(?m)^name = "[^"]*"', 'name = "stressed"', doc, count=1)
    args.out.mkdir(parents=True, exist_ok=True)
    path = args.out / "stressed.toml"
    path.write_text(doc)
    s = replay_scenario(str(path), args.out, plots=False)
    print(s["outcome"], s["truth_sha256"], s.get("link"))
    return 0


if __name__ == "__main__":
    sys.exit(main())
