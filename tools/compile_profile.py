"""Where a cold numba compile spends its time: one line per compiled function and signature.

    python tools/compile_profile.py                       # tests/warm_kernels.py on an empty cache
    python tools/compile_profile.py -- -m hale_sitl.cli fly --fast --no-gcs --duration 1
    python tools/compile_profile.py --cache-dir DIR ...   # keep (or reuse) that cache
    python tools/compile_profile.py --path TREE -- -c ... # TREE on PYTHONPATH (default: this tree)

Runs ``python ARGS`` (default: the suite's warm-up, ``tests/warm_kernels.py``) with NUMBA_CACHE_DIR
pointed at an empty folder, so every kernel compiles, and with a ``sitecustomize`` on PYTHONPATH that
registers a listener of numba's ``numba:compile`` event in that process and in every Python
subprocess it starts that keeps PYTHONPATH (the warm-up's second part; not the reference commit's
flight, whose PYTHONPATH is its tree only: ``--path`` runs such a script on its own).  Each compile is
timed from its start event to its end event, on the thread's CPU clock and on the wall clock;
nested compiles (a callee typed for its caller) are subtracted from the caller, so the "own" column
adds up to the process's compile time.  numba fires the event only for real compiles (a cache hit
does not), so a function listed twice was compiled twice: two signatures, or two processes.
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import tempfile
import time
from collections import defaultdict
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
OUT_ENV = "HALE_SITL_COMPILE_PROFILE"

SITECUSTOMIZE = r'''
import atexit, json, os, threading, time
try:
    from numba.core import event as _ev
except Exception:  # no numba in this interpreter
    _ev = None
if _ev is not None:
    _stack, _rows = [], []

    class _Compiles(_ev.Listener):
        def on_start(self, event):
            _stack.append([time.thread_time(), time.monotonic(), 0.0])

        def on_end(self, event):
            c0, w0, nested = _stack.pop()
            cpu = time.thread_time() - c0
            d = event.data or {}
            disp = d.get("dispatcher")
            py = getattr(disp, "py_func", None)
            code = getattr(py, "__code__", None)
            _rows.append(dict(name=getattr(py, "__qualname__", str(disp)),
                              module=getattr(py, "__module__", "?"),
                              file=getattr(code, "co_filename", "?"),
                              args=str(d.get("args")), cpu=cpu, wall=time.monotonic() - w0,
                              own=cpu - nested, pid=os.getpid(), depth=len(_stack)))
            if _stack:
                _stack[-1][2] += cpu

    _ev.register("numba:compile", _Compiles())

    def _dump():
        if _rows:
            path = os.path.join(os.environ["%s"], "%%d.jsonl" %% os.getpid())
            with open(path, "w") as f:
                for r in _rows:
                    f.write(json.dumps(r) + "\n")

    atexit.register(_dump)
''' % OUT_ENV


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--cache-dir", help="NUMBA_CACHE_DIR to use (default: a new empty folder, removed after)")
    p.add_argument("--path", help="the tree on PYTHONPATH after the listener (default: this one)")
    p.add_argument("--top", type=int, default=60, help="lines to print (default 60)")
    p.add_argument("args", nargs="*", help="after --: python's arguments (default: tests/warm_kernels.py)")
    a = p.parse_args(argv)
    with tempfile.TemporaryDirectory(prefix="compile-profile-") as tmp:
        site, out = Path(tmp, "site"), Path(tmp, "out")
        site.mkdir()
        out.mkdir()
        (site / "sitecustomize.py").write_text(SITECUSTOMIZE)
        cache = a.cache_dir or str(Path(tmp, "numba-cache"))
        env = dict(os.environ, NUMBA_CACHE_DIR=cache, **{OUT_ENV: str(out)},
                   PYTHONPATH=os.pathsep.join([str(site), a.path or str(ROOT)] + ([] if a.path else [os.environ.get("PYTHONPATH", "")])))
        env["HALE_SITL_TEST_NO_WARMUP"] = "1"
        cmd = [sys.executable, *(a.args or [str(ROOT / "tests" / "warm_kernels.py")])]
        t0, load0 = time.monotonic(), os.getloadavg()[0]
        r = subprocess.run(cmd, cwd=a.path or ROOT, env=env, stdin=subprocess.DEVNULL)
        wall = time.monotonic() - t0
        rows = [json.loads(x) for f in sorted(out.glob("*.jsonl")) for x in f.read_text().splitlines()]
    report(rows, a.top)
    print(f"command: {' '.join(cmd)}: exit {r.returncode}, {wall:.1f} s wall, load {load0:.2f} -> "
          f"{os.getloadavg()[0]:.2f}")
    return r.returncode


def short_file(path: str) -> str:
    s = str(path)
    for marker in ("/tests/__pycache__/", "/hale_sitl/", "/tests/"):
        if marker in s:
            return s[s.index(marker) + 1:]
    return s


def report(rows, top: int) -> None:
    pids = sorted({r["pid"] for r in rows})
    print(f"{len(rows)} compiles in {len(pids)} process(es); own CPU s (callees excluded), inclusive CPU s, "
          "process, function, file, signature (truncated)")
    for r in sorted(rows, key=lambda r: -r["own"])[:top]:
        print(f"{r['own']:7.2f} {r['cpu']:7.2f}  p{pids.index(r['pid'])} {r['name']:<28} {short_file(r['file']):<48} "
              f"{r['args'][:70]}")
    by_fn = defaultdict(lambda: [0.0, 0])
    for r in rows:
        k = (r["name"], short_file(r["file"]))
        by_fn[k][0] += r["own"]
        by_fn[k][1] += 1
    print("\nby function (own CPU s summed over its compiles, number of compiles):")
    for (name, f), (s, n) in sorted(by_fn.items(), key=lambda kv: -kv[1][0])[:top]:
        print(f"{s:7.2f} x{n}  {name:<28} {f}")
    for pid in pids:
        own = sum(r["own"] for r in rows if r["pid"] == pid)
        print(f"process p{pids.index(pid)} (pid {pid}): {own:.1f} s CPU compiling")
    print(f"all: {sum(r['own'] for r in rows):.1f} s CPU compiling")


if __name__ == "__main__":
    sys.exit(main())
