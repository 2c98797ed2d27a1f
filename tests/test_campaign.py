"""Campaigns (issue 14): files, cases and seeds, Dask (LocalCluster and a real scheduler with a worker
killed), resume, replay of one case alone, the report, bad files.

The campaign flown here: 6 cases (not the issue's 12, for time on this shared 2-core machine: a
lockstep case costs 3-6 s of wall time of which ~2 s is fixed -- trim, plant, autopilot start), 3 s
of flight each, in lockstep with the bundled autopilot: a vertical 1-cosine gust whose amplitude is
swept over 3 values, each flown twice in Dryden turbulence of random intensity.  It is flown
serially in this process, on a LocalCluster of 2 workers (``hale-sitl campaign`` as a user runs it),
and on a ``dask scheduler`` with two ``dask worker`` processes on loopback, one of them killed
mid-campaign.  The serial run is the reference the others must reproduce row for row.
"""

from __future__ import annotations

import json
import math
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest

pq = pytest.importorskip("pyarrow.parquet")
pytest.importorskip("dask.distributed")

from hale_sitl.campaign.case import row_for_comparison  # noqa: E402
from hale_sitl.campaign.engine import run_campaign  # noqa: E402
from hale_sitl.campaign.report import severity  # noqa: E402
from hale_sitl.campaign.spec import CampaignError, load_campaign, parse_campaign  # noqa: E402

SHARED = pytest.mark.xdist_group("campaign_serial")
"""The tests of the serial reference campaign (``serial``, a module fixture) run on one xdist worker
(``--dist loadgroup``): split, it would be flown once in each worker.  The other tests go to either."""

SITL = [sys.executable, "-m", "hale_sitl.cli"]
DASK = str(Path(sys.executable).with_name("dask"))
AMPLITUDES = [1.0, 4.0, 7.0]
TIP_BOUND_M = 2.0
"""The sweep's tip-deflection bound: above the trim's 1.25 m (the bundled aircraft at 50 m/s, 18 km) plus
what a 1 m/s gust adds, below what a 7 m/s gust adds, so that it splits the sweep."""

CAMPAIGN = f"""
name = "test_sweep"
seed = 11
monte_carlo = 2

[scenario]
duration_s = 3.0

[scenario.flight]
altitude_m = 18000.0

[[scenario.gust]]
kind = "vertical"
gradient_m = 25.0
amplitude_m_s = 5.0
start_s = 0.5

[scenario.turbulence]
sigma_m_s = 1.0
start_s = 0.2

[scenario.criteria]
tip_deflection_max_m = {TIP_BOUND_M}
root_bending_moment_max_nm = 90000.0

[grid]
"gust[0].amplitude_m_s" = {AMPLITUDES!r}

[random]
"turbulence.sigma_m_s" = {{ uniform = [0.2, 2.0] }}
"""
N_CASES = len(AMPLITUDES) * 2


def trim_tip_deflection_m() -> float:
    """|tip deflection| of the bundled aircraft's complete-model trim at 50 m/s, 18 km [m]."""
    from hale_sitl.analysis.trim import trim_complete
    from hale_sitl.environment.atmosphere import environment_vector
    from hale_sitl.model.model import FlexibleAircraft

    fa = FlexibleAircraft.from_file()
    return abs(fa.tip_values(trim_complete(fa, 50.0, environment_vector(18000.0)).x0)["tip_deflection_r_m"])


def _env():
    root = str(Path(__file__).resolve().parents[1])
    return dict(os.environ, PYTHONPATH=root + os.pathsep + os.environ.get("PYTHONPATH", ""), PYTHONUNBUFFERED="1")


def _rows(folder) -> list[dict]:
    return sorted(pq.read_table(Path(folder) / "results.parquet").to_pylist(), key=lambda r: r["case"])


def _comparable(rows):
    return [row_for_comparison(r) for r in rows]


def assert_same_rows(rows, ref):
    """The same cases, and the same row for each (timing and worker aside) -- except where either
    flight had a lockstep stall: the wall clock reached it (docs/campaigns.md), which on a machine
    loaded enough can change the flight (seen here at load 4-9 on 2 cores); those are counted, and at
    least half of the cases must be clean."""
    assert [r["case"] for r in rows] == [r["case"] for r in ref]
    clean = [(a, b) for a, b in zip(rows, ref) if not (a.get("stalls") or b.get("stalls"))]
    assert 2 * len(clean) >= len(ref), f"{len(ref) - len(clean)} of {len(ref)} cases stalled: the machine is too loaded"
    for a, b in clean:
        assert row_for_comparison(a) == row_for_comparison(b), (a, b)


@pytest.fixture(scope="module")
def camp_file(tmp_path_factory) -> Path:
    p = tmp_path_factory.mktemp("campaign") / "sweep.toml"
    p.write_text(CAMPAIGN)
    return p


@pytest.fixture(scope="module")
def serial(camp_file, tmp_path_factory):
    """The reference: every case one after another in this process (no Dask)."""
    out = tmp_path_factory.mktemp("serial")
    figures = run_campaign(load_campaign(camp_file), out, serial=True, stream=open(os.devnull, "w"))
    return out, figures


# ------------------------------------------------------------------ the file and the cases
def test_cases_grid_draws_and_seeds(camp_file):
    c = load_campaign(camp_file)
    assert c.n_cases == N_CASES
    # the grid: each amplitude twice (monte_carlo = 2), first axis slowest
    amps = [c.case(i).parameters["gust[0].amplitude_m_s"] for i in range(N_CASES)]
    assert amps == [a for a in AMPLITUDES for _ in range(2)]
    # the draws: inside the distribution, different per case, and the case's scenario flies them
    for i in range(N_CASES):
        case = c.case(i)
        s = case.parameters["turbulence.sigma_m_s"]
        assert 0.2 <= s <= 2.0
        assert case.scenario.turbulence.sigma_m_s == s
        assert case.scenario.gusts[0].amplitude_m_s == amps[i]
        assert case.scenario.seed == case.seed
    assert len({c.case(i).seed for i in range(N_CASES)}) == N_CASES
    assert len({c.case(i).parameters["turbulence.sigma_m_s"] for i in range(N_CASES)}) == N_CASES
    # the documented derivation: SeedSequence(campaign seed, spawn_key=(i,)), child 1 -> the scenario seed
    ss = np.random.SeedSequence(11, spawn_key=(5,)).spawn(2)
    assert c.case(5).seed == int(ss[1].generate_state(1, np.uint64)[0]) >> 1
    assert c.case(5).parameters["turbulence.sigma_m_s"] == np.random.default_rng(ss[0]).uniform(0.2, 2.0)
    # case 5 alone, from a fresh parse, is the same case (nothing depends on the other cases)
    again = parse_campaign(__import__("tomllib").loads(CAMPAIGN), str(camp_file)).case(5)
    assert (again.seed, again.parameters, again.scenario) == (c.case(5).seed, c.case(5).parameters,
                                                               c.case(5).scenario)


def test_dask_and_pyarrow_load_only_with_a_campaign():
    """The extra is imported by the campaign command alone: the CLI, the scenario replay and the
    campaign file's parser load neither Dask nor pyarrow."""
    code = ("import sys, hale_sitl.cli, hale_sitl.scenario.replay, hale_sitl.campaign.spec, hale_sitl.campaign.case\n"
            "hale_sitl.cli.build_parser()\n"
            "print(sorted({m.split('.')[0] for m in sys.modules} & {'dask', 'distributed', 'pyarrow'}))")
    r = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=120, env=_env())
    assert r.returncode == 0, r.stderr
    assert r.stdout.strip() == "[]", r.stdout


def test_progress_line_counts_and_rates():
    from hale_sitl.campaign.progress import Progress

    kept = [{"passed": True, "outcome": "completed"}, {"passed": False, "outcome": "diverged"}]
    p = Progress("sweep", 10, kept=kept, stream=open(os.devnull, "w"))
    p.start = 0.0
    p.add({"passed": True, "outcome": "completed"})
    p.running = 2
    # this run: 1 case in 60 s = 1 case/min; 7 cases left -> 7 min
    assert p.line(now=60.0) == ("sweep: 3/10 done (2 pass, 1 fail, 1 not completed), 2 running, 1.0 cases/min, "
                                "ETA 7 min 00 s")


def test_grid_range_forms():
    from hale_sitl.campaign.spec import grid_values

    def fail(why):
        raise CampaignError(why)

    assert grid_values("40:60:5", fail) == [40.0, 45.0, 50.0, 55.0, 60.0]
    assert grid_values({"start": 16000, "stop": 20000, "step": 1000}, fail) == [16000.0, 17000.0, 18000.0,
                                                                                  19000.0, 20000.0]
    assert grid_values("10:120:10", fail)[-1] == 120.0 and len(grid_values("10:120:10", fail)) == 12
    assert grid_values("0.1:0.3:0.1", fail) == [0.1, 0.2, 0.3]
    with pytest.raises(CampaignError, match="step"):
        grid_values("1:2:0", fail)


# ------------------------------------------------------------------ serial, LocalCluster, replay
@SHARED
def test_serial_campaign_rows_measure_the_flights(serial):
    out, figures = serial
    rows = _rows(out)
    assert [r["case"] for r in rows] == list(range(N_CASES))
    assert all(r["outcome"] == "completed" and r["error"] is None for r in rows), rows
    assert figures["cases_run"] == N_CASES
    # the swept amplitude reaches the physics: the peak tip deflection grows with the gust amplitude
    # (means over the two draws; turbulence of sigma <= 2 m/s moves it far less than 2 m/s of gust)
    by_amp = [np.mean([r["tip_deflection_max_m"] for r in rows if r["gust[0].amplitude_m_s"] == a]) for a in AMPLITUDES]
    assert all(b > a for a, b in zip(by_amp, by_amp[1:])), by_amp
    # a gust only adds to the trim's tip deflection (the complete model's level trim at 50 m/s, 18 km: the
    # static equilibrium, solved apart from the flights)
    tip0 = trim_tip_deflection_m()
    assert 1.0 < tip0 < min(by_amp)
    # RMS about the trim is below the peak excursion about it, and positive
    for r in rows:
        assert 0 < r["tip_deflection_rms_m"] < r["tip_deflection_max_m"] - tip0
    # pass/fail is the bound: the columns agree with the measured values and the bound of the file
    for r in rows:
        assert r["pass.tip_deflection_max_m"] == (r["tip_deflection_max_m"] <= TIP_BOUND_M)
        assert r["passed"] == (r["pass.tip_deflection_max_m"] and r["pass.root_bending_moment_max_nm"])
    assert {r["passed"] for r in rows} == {True, False}, "the bound should split this sweep"


@SHARED
def test_local_cluster_gives_the_serial_rows_and_one_case_replays_alone(camp_file, serial, tmp_path):
    out = tmp_path / "local"
    r = subprocess.run(SITL + ["campaign", str(camp_file), "--out", str(out), "--workers", "2"],
                       capture_output=True, text=True, timeout=300, env=_env())
    assert r.returncode == 0, r.stderr[-3000:]
    assert f"{N_CASES}/{N_CASES} done" in r.stderr  # the progress line
    rows = _rows(out)
    assert_same_rows(rows, _rows(serial[0]))
    assert len({row["worker"] for row in rows}) == 2  # both workers flew cases
    runs = json.loads((out / "runs.json").read_text())
    assert runs[-1]["workers"] == 2 and runs[-1]["cases_run"] == N_CASES
    # one case alone, rebuilt from the campaign folder: the same truth bit for bit, the same metrics
    k = next((i for i in (5, 4, 3, 2, 1, 0) if not rows[i]["stalls"]), 5)
    r = subprocess.run(SITL + ["replay", "--from-campaign", str(out), "--case", str(k), "--json"],
                       capture_output=True, text=True, timeout=180, env=_env())
    assert r.returncode == 0, r.stderr[-3000:]
    doc = json.loads(r.stdout)
    if doc["summary"]["stalls"] or rows[k]["stalls"]:
        pytest.skip("a lockstep stall (machine too loaded): the replay need not be bit for bit")
    assert doc["summary"]["truth_sha256"] == rows[k]["truth_sha256"]
    for m in ("tip_deflection_max_m", "root_bending_moment_max_nm", "tip_twist_rms_deg", "bank_max_deg"):
        assert doc["metrics"][m] == rows[k][m], m
    assert (out / "replay" / f"case-{k:06d}" / "wing.png").is_file()  # the replay keeps its logs and plots


@SHARED
def test_report_lists_the_worst_cases_with_their_replay_commands(serial):
    out = serial[0]
    text = (out / "report.md").read_text()
    for png in ("passfail.png", "exceedance.png", "histograms.png"):
        assert f"]({png})" in text
        assert (out / png).read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    rows = _rows(out)
    bounds = {"tip_deflection_max_m": TIP_BOUND_M, "root_bending_moment_max_nm": 90000.0}
    ratio = {r["case"]: max(r["tip_deflection_max_m"] / TIP_BOUND_M, r["root_bending_moment_max_nm"] / 9e4) for r in rows}
    worst = max(ratio, key=ratio.get)
    assert severity(rows[worst], bounds) == ratio[worst]
    lines = [ln for ln in text.splitlines() if "--from-campaign" in ln]
    assert len(lines) == N_CASES  # fewer than ten cases: all of them, worst first
    assert lines[0].startswith(f"| {worst} |") and f"--case {worst}`" in lines[0]


# ------------------------------------------------------------------ a real scheduler, a worker killed
def _start(cmd, log):
    return subprocess.Popen(cmd, stdout=log, stderr=subprocess.STDOUT, env=_env(), start_new_session=True)


def _stop(p):
    if p.poll() is None:
        try:
            os.killpg(p.pid, signal.SIGKILL)
        except ProcessLookupError:
            pass
    p.wait(timeout=30)


@SHARED
def test_scheduler_and_workers_on_loopback_survive_a_killed_worker(camp_file, serial, tmp_path):
    sfile = tmp_path / "scheduler.json"
    logs = open(tmp_path / "dask.log", "w")
    procs, watcher = [], None
    try:
        procs.append(_start([DASK, "scheduler", "--host", "127.0.0.1", "--port", "0", "--no-dashboard",
                             "--scheduler-file", str(sfile)], logs))
        deadline = time.monotonic() + 60
        while not sfile.exists() and time.monotonic() < deadline:
            time.sleep(0.2)
        assert sfile.exists(), (tmp_path / "dask.log").read_text()
        address = json.loads(sfile.read_text())["address"]
        assert address.startswith("tcp://127.0.0.1:")
        for name in ("w0", "w1"):
            procs.append(_start([DASK, "worker", "--scheduler-file", str(sfile), "--nthreads", "1", "--no-nanny",
                                 "--no-dashboard", "--host", "127.0.0.1", "--name", name, "--death-timeout", "30"],
                                logs))
        from dask.distributed import Client

        watcher = Client(address, timeout="30s")  # a second client: the test's view of the scheduler
        watcher.wait_for_workers(2, timeout=90)
        out = tmp_path / "remote"
        camp = _start(SITL + ["campaign", str(camp_file), "--out", str(out), "--scheduler", address], logs)
        procs.append(camp)
        # kill worker w0 (and its autopilot) once the first case is in and w0 is flying another one.
        # The scheduler says which; w0 is frozen (SIGSTOP) first so that the case cannot finish between
        # the look and the kill.
        victim = procs[1]
        in_flight = set()
        with watcher:
            w0 = [a for a, w in watcher.scheduler_info()["workers"].items() if w.get("name") == "w0"]
            assert w0, watcher.scheduler_info()
            deadline = time.monotonic() + 180
            while time.monotonic() < deadline and camp.poll() is None and not in_flight:
                if (out / "results.parquet").exists() and len(_rows(out)) >= 1:
                    os.killpg(victim.pid, signal.SIGSTOP)
                    time.sleep(1.0)  # what w0 sent before it froze has reached the scheduler
                    keys = watcher.processing(workers=w0).get(w0[0], [])
                    in_flight = {int(str(k).rsplit("-", 1)[1]) for k in keys if str(k).startswith("hale-case-")}
                    if not in_flight:  # between two cases: thaw and look again
                        os.killpg(victim.pid, signal.SIGCONT)
                time.sleep(0.1)
            assert in_flight and camp.poll() is None, (tmp_path / "dask.log").read_text()[-3000:]
            os.killpg(victim.pid, signal.SIGKILL)
            victim.wait(timeout=30)
        assert camp.wait(timeout=240) == 0, (tmp_path / "dask.log").read_text()[-3000:]
        rows = _rows(out)
        assert_same_rows(rows, _rows(serial[0]))  # no case lost, none changed
        for k in in_flight:  # the killed worker's cases, flown again by w1
            assert rows[k]["worker"].endswith(f":{procs[2].pid}"), (k, rows[k]["worker"])
    finally:
        if watcher is not None:
            watcher.close()
        for p in reversed(procs):
            _stop(p)
        logs.close()


# ------------------------------------------------------------------ resume
BATCH = CAMPAIGN.replace('monte_carlo = 2', 'monte_carlo = 2\nmode = "batch"').replace("duration_s = 3.0",
                                                                                   "duration_s = 2.0")


def test_resume_after_a_killed_campaign_runs_only_the_missing_cases(tmp_path):
    """A batch campaign (the plant alone, controls at trim: ~1 s a case) killed with SIGKILL after a
    few cases, then --resume: the kept rows are untouched, only the missing cases are flown, and
    the table equals an uninterrupted run's."""
    f = tmp_path / "batch.toml"
    f.write_text(BATCH)
    n = len(AMPLITUDES) * 2
    out = tmp_path / "out"
    p = subprocess.Popen(SITL + ["campaign", str(f), "--out", str(out), "--serial"], stdout=subprocess.DEVNULL,
                         stderr=subprocess.DEVNULL, env=_env())
    try:
        deadline = time.monotonic() + 120
        while time.monotonic() < deadline and p.poll() is None:
            if (out / "results.parquet").exists() and len(_rows(out)) >= 2:
                break
            time.sleep(0.05)
    finally:
        p.kill()
        p.wait()
    before = _rows(out)
    assert 2 <= len(before) < n, len(before)
    r = subprocess.run(SITL + ["campaign", str(f), "--out", str(out), "--serial", "--resume"], capture_output=True,
                       text=True, timeout=300, env=_env())
    assert r.returncode == 0, r.stderr[-3000:]
    after = _rows(out)
    assert [x["case"] for x in after] == list(range(n))
    kept = {x["case"]: x for x in before}
    for x in after:
        if x["case"] in kept:
            assert x == kept[x["case"]]  # wall time and worker included: not flown again
    new_workers = {x["worker"] for x in after if x["case"] not in kept}
    assert new_workers and not new_workers & {x["worker"] for x in before}
    runs = json.loads((out / "runs.json").read_text())
    assert runs[-1]["cases_run"] == n - len(before) and runs[-1]["cases_kept_from_before"] == len(before)
    # the same table as an uninterrupted run
    ref = tmp_path / "ref"
    run_campaign(load_campaign(f), ref, serial=True, stream=open(os.devnull, "w"), report=False)
    assert _comparable(after) == _comparable(_rows(ref))
    # batch: open loop, so no autopilot and every case completes with the controls at trim
    assert all(x["outcome"] == "completed" for x in after)
    # resuming a finished campaign runs nothing
    r = subprocess.run(SITL + ["campaign", str(f), "--out", str(out), "--serial", "--resume"], capture_output=True,
                       text=True, timeout=120, env=_env())
    assert r.returncode == 0 and json.loads((out / "runs.json").read_text())[-1]["cases_run"] == 0


def test_a_crash_and_a_divergence_are_rows_and_the_campaign_goes_on(tmp_path, capsys):
    """Batch (the plant alone): at 8 m/s the trim needs 88 deg of pitch and the plant refuses to start
    (an exception: outcome error); at 160 m/s, 87 % of the trim limit at 18 km (185 m/s, docs/model.md),
    the wing's static aeroelastic response already bends the trim's tip some 12 m (1.25 m at 50 m/s) and
    a 60 m/s gust takes it past the divergence check (0.4 half-span = 14.66 m: outcome diverged, with the
    metrics up to there).  (At 50 m/s the bundled aircraft rides that gust out, 14.5 m at the tip.)"""
    from hale_sitl.cli import main

    f = tmp_path / "div.toml"
    f.write_text('''
mode = "batch"
[scenario]
duration_s = 3.0
[[scenario.gust]]
kind = "vertical"
gradient_m = 25.0
amplitude_m_s = 60.0
start_s = 0.5
[grid]
"flight.speed_m_s" = [8.0, 160.0]
''')
    assert main(["campaign", str(f), "--out", str(tmp_path / "out"), "--serial"]) == 1  # a case raised
    crash, div = _rows(tmp_path / "out")
    assert crash["outcome"] == "error" and "DivergenceError" in crash["error"] and "pitch" in crash["error"]
    assert crash["tip_deflection_max_m"] is None and crash["passed"] is False
    assert div["outcome"] == "diverged" and "tip deflection" in div["error"]
    assert abs(div["tip_deflection_max_m"]) > 14.66 and div["passed"] is False
    assert "## Not completed" in (tmp_path / "out" / "report.md").read_text()


# ------------------------------------------------------------------ bad input
GOOD = CAMPAIGN


def _bad(old, new):
    assert old in GOOD, old
    return GOOD.replace(old, new, 1)


BAD = [
    ("unknown top-level key", "samples = 3\n" + GOOD, "samples: unknown key"),
    ("grid step 0", _bad(f'"gust[0].amplitude_m_s" = {AMPLITUDES!r}', '"gust[0].amplitude_m_s" = "1:5:0"'),
     "grid.gust[0].amplitude_m_s: step must be > 0"),
    ("unknown distribution", _bad("uniform = [0.2, 2.0]", "gamma = [0.2, 2.0]"),
     "random.turbulence.sigma_m_s: gamma: unknown distribution"),
    ("index out of range", _bad('"turbulence.sigma_m_s"', '"gust[1].amplitude_m_s"'),
     "random.gust[1].amplitude_m_s: index 1 out of range"),
    ("a case that is not a valid scenario", _bad(f'"gust[0].amplitude_m_s" = {AMPLITUDES!r}',
                                                 '"gust[0].gradient_m" = [25.0, -5.0]'),
     "case 2 (gust[0].gradient_m = -5"),
    ("a dotted key where the base has a value", _bad('"turbulence.sigma_m_s" = { uniform = [0.2, 2.0] }',
                                                     'turbulence.sigma_m_s.low = 0.2'),
     "random.turbulence.sigma_m_s: low: unknown distribution"),
    ("unknown metric", GOOD.replace('seed = 11', 'seed = 11\nmetrics = ["tip_deflection_max_m", "g_load"]'),
     "metrics[1]: 'g_load': unknown metric"),
    ("varied seed", _bad('"turbulence.sigma_m_s"', '"seed"'), "random.seed: cannot be varied"),
    ("bad value in the base", _bad("sigma_m_s = 1.0", "sigma_m_s = -1.0"), "scenario: turbulence.sigma_m_s: must be > 0"),
    ("normal sd", _bad("uniform = [0.2, 2.0]", "normal = [1.0, 0.0]"), "random.turbulence.sigma_m_s: normal: sd"),
]


@pytest.mark.parametrize("text, word", [(b[1], b[2]) for b in BAD], ids=[b[0] for b in BAD])
def test_bad_campaign_file_is_one_line_exit_2_and_creates_nothing(tmp_path, text, word):
    (tmp_path / "c.toml").write_text(text)
    r = subprocess.run(SITL + ["campaign", "c.toml", "--out", "out"], cwd=tmp_path, capture_output=True, text=True,
                       timeout=60, env=_env())
    lines = [ln for ln in r.stderr.splitlines() if ln.strip()]
    assert r.returncode == 2, r.stderr
    assert len(lines) == 1 and "Traceback" not in r.stderr, r.stderr
    assert lines[0].startswith("hale-sitl campaign: error: c.toml: ") and word in lines[0], lines[0]
    assert sorted(p.name for p in tmp_path.iterdir()) == ["c.toml"]


@SHARED
def test_a_folder_holding_a_campaign_is_refused_and_kept(camp_file, serial, tmp_path, capsys):
    """In this process (hale_sitl.cli.main, as the command line calls it): a folder is never overwritten,
    --resume needs the same campaign, bad options and cases are one line with exit 2."""
    from hale_sitl.cli import main

    out = serial[0]
    before = {p.name: p.stat().st_mtime_ns for p in out.iterdir()}
    other = camp_file.parent / "other.toml"
    other.write_text(CAMPAIGN.replace("seed = 11", "seed = 12"))
    for argv, word in ((["campaign", str(camp_file), "--out", str(out)], "already holds a campaign"),
                       (["campaign", str(camp_file), "--out", str(tmp_path / "empty"), "--resume"], "holds no campaign"),
                       (["campaign", str(camp_file), "--out", str(out), "--workers", "0"], "--workers"),
                       (["campaign", str(camp_file), "--out", str(out), "--scheduler", "nonsense"], "--scheduler"),
                       (["campaign", str(other), "--out", str(out), "--resume"], "holds another campaign"),
                       (["replay", "--from-campaign", str(out), "--case", str(N_CASES)], f"--case {N_CASES}")):
        capsys.readouterr()
        assert main(argv) == 2, argv
        err = capsys.readouterr().err
        lines = [ln for ln in err.splitlines() if ln.strip()]
        assert len(lines) == 1 and word in lines[0], (argv, err)
    assert {p.name: p.stat().st_mtime_ns for p in out.iterdir()} == before  # nothing touched
    assert not (tmp_path / "empty").exists()
