"""``hale-sitl plant --hil tcpin:...`` end to end: a PX4-like client process
connects to the CLI's TCP server (PX4's default simulator transport) and
flies 3 s in lockstep; the CLI exits 0 and leaves a readable truth log and
tlog."""

import json
import multiprocessing
import socket
import subprocess
import sys

import numpy as np

from hale_sitl.runtime.recorder import read_truth
from tests.test_hil_loop import px4_client


def free_port():
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def test_cli_lockstep_over_tcp(tmp_path):
    port = free_port()
    log = tmp_path / "run"
    cli = subprocess.Popen([sys.executable, "-m", "hale_sitl.cli", "plant", "--hil", f"tcpin:127.0.0.1:{port}",
                            "--duration", "3", "--log-dir", str(log), "--seed", "4", "--connect-timeout", "40"],
                           stderr=subprocess.PIPE, text=True)
    # near-trim commands (the client does not know the exact trim here; the
    # check is on the link and the actuators, not on holding trim)
    trim = [0.3, 0.3, 0.3, 0.3, 0.0, -0.3, 0.0]
    out = tmp_path / "client.npz"
    proc = multiprocessing.get_context("fork").Process(target=px4_client, args=(f"tcp:127.0.0.1:{port}", str(out), trim, 3.0))
    proc.start()
    try:
        _, err = cli.communicate(timeout=120)
    finally:
        proc.join(timeout=20)
        if proc.is_alive():
            proc.terminate()
    assert cli.returncode == 0, err
    summary = json.loads(err.strip().splitlines()[-1])
    assert summary["mode"] == "lockstep" and summary["sim_time_s"] == 3.0 and summary["lockstep_timeouts"] == 0
    rec = dict(np.load(out))
    assert len(rec["sensor"]) == 750
    truth = read_truth(log)
    assert len(truth["t"]) == 1501
    # the commands the client sent are the ones the actuators held (float32 on the wire)
    np.testing.assert_allclose(truth["command"][-1], np.float32(trim), rtol=0, atol=0)
    assert (log / "plant.tlog").stat().st_size > 750 * 60
