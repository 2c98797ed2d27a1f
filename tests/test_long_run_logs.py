"""What a run of days writes: ``--no-hil-tlog`` (fly, plant, the bundled
autopilot) drops the two HIL tlogs (every frame of the lockstep link, about
250 MB each per simulated hour, docs/runtime.md) and nothing else."""

import json
import subprocess
import sys

import numpy as np

from hale_sitl.runtime.recorder import read_truth

from .helpers import bundled_schedule


def test_fly_without_hil_tlogs_writes_the_other_logs_and_flies_the_same(tmp_path):
    gains = tmp_path / "gains.json"
    gains.write_text(json.dumps(bundled_schedule([45.0, 50.0, 55.0], 18000.0)))
    runs = {}
    for name, extra in (("with", []), ("without", ["--no-hil-tlog"])):
        log = tmp_path / name
        cmd = [sys.executable, "-m", "hale_sitl.cli", "fly", "--fast", "--gains", str(gains), "--log-dir", str(log),
               "--duration", "2", "--feedback", "full", "--no-gcs", "--no-noise", "--perturb", "v=1", *extra]
        p = subprocess.run(cmd, capture_output=True, text=True, timeout=240, stdin=subprocess.DEVNULL)
        assert p.returncode == 0, p.stdout + p.stderr
        runs[name] = log
    names = {k: sorted(f.name for f in v.iterdir()) for k, v in runs.items()}
    assert {"plant-hil.tlog", "autopilot-hil.tlog"} <= set(names["with"])
    assert set(names["with"]) - set(names["without"]) == {"plant-hil.tlog", "autopilot-hil.tlog"}, names
    assert "autopilot.npz" in names["without"]
    a, b = read_truth(runs["with"]), read_truth(runs["without"])
    assert a["t"][-1] >= 2.0 - 1e-9
    np.testing.assert_array_equal(a["x"], b["x"])  # the logs are not in the loop: the same flight bit for bit
