"""Sweeps run: a grid, a Monte-Carlo and a bisection on short cases, in this process, on a local
process pool and on a Dask LocalCluster, with the same table bit for bit (wall time aside); an
interrupted sweep keeps its finished runs and --resume runs only the missing ones."""

from __future__ import annotations

import json

import numpy as np
import pandas as pd
import pytest

import flexpin
from flexpin.cli import main
from flexpin.study import SweepInterrupted, load_sweep_file, sweep

HEAD = """
name = "t"
t_final = {t_final}
[controller]
kind = "adaptive"
"""

GRID = """
[sweep]
mode = "grid"
[[sweep.parameters]]
field = "payload.mass"
values = [1500.0, 15000.0]
[[sweep.parameters]]
field = "robot.stiffness"
values = [1.0, 4.0]
"""

MC = """
[sweep]
mode = "montecarlo"
runs = 4
seed = 7
[[sweep.parameters]]
field = "payload.mass"
scale = true
distribution = "uniform"
low = 0.5
high = 1.5
[[sweep.parameters]]
field = "payload.inertia"
scale = true
distribution = "normal"
mean = 1.0
std = 0.2
low = 0.5
high = 1.5
[[sweep.parameters]]
field = "controller.mu"
distribution = "lognormal"
median = 0.97
sigma = 0.01
high = 0.999
"""

# a short manoeuvre diverges (the tip error bound) within a second; a long one does not
SEARCH = """
[trajectory]
T = 12.0
[sweep]
mode = "search"
[[sweep.parameters]]
field = "trajectory.T"
low = 1.5
high = 12.0
tolerance = 3.0
"""


def _file(tmp_path, body: str, t_final: float) -> str:
    p = tmp_path / "sweep.toml"
    p.write_text(HEAD.format(t_final=t_final) + body)
    return str(p)


def _same(a: pd.DataFrame, b: pd.DataFrame) -> None:
    a, b = a.drop(columns=["wall_s", "cpu_s"]), b.drop(columns=["wall_s", "cpu_s"])
    pd.testing.assert_frame_equal(a, b, check_exact=True)


@pytest.fixture(scope="module")
def dask_client():
    distributed = pytest.importorskip("distributed")
    cluster = distributed.LocalCluster(n_workers=1, threads_per_worker=1, processes=False, dashboard_address=None)
    client = distributed.Client(cluster)
    yield client
    client.close()
    cluster.close()


def test_grid_same_table_in_process_pool_and_dask(tmp_path, dask_client):
    f = _file(tmp_path, GRID, 0.3)
    one = sweep(f, tmp_path / "one", workers=1, progress=False)
    two = sweep(f, tmp_path / "two", workers=2, progress=False, plots=False)
    dk = sweep(f, tmp_path / "dask", client=dask_client, progress=False, plots=False)
    t = one.table
    assert len(t) == 4 and list(t["run_id"]) == [f"t-{i:04d}" for i in range(4)]
    assert (t["verdict"] == "stable").all()
    _same(t, two.table)
    _same(t, dk.table)
    _same(t, flexpin.load_sweep(tmp_path / "one"))  # parquet round trip
    csv = pd.read_csv(tmp_path / "one" / "runs.csv")
    assert np.array_equal(csv["rms_y"].to_numpy(), t["rms_y"].to_numpy())  # CSV round-trips every float
    # the stiffness multiplier is applied (both booms' EI read back from the run) and stiffer booms deflect less
    assert np.allclose(t["robot.flexible.link2.EI_y"] / t["robot.stiffness"], 4617120.0, rtol=1e-12)
    heavy = t[t["payload.mass"] == 15000.0].set_index("robot.stiffness")["max_tip_deflection"]
    assert heavy[4.0] < heavy[1.0]
    # c_t and J_t follow m_t (the paper's scaling), from the simulation's own metadata
    assert np.allclose(t["applied.c_x"], 5.0 * t["payload.mass"], rtol=1e-12)
    for name in ("rms_hist.png", "stability_map.png", "verdict_payload.mass.png", "verdict_robot.stiffness.png"):
        assert (tmp_path / "one" / name).stat().st_size > 1000


def test_montecarlo_seeds_and_applied_values_recorded_and_dask_identical(tmp_path, dask_client):
    f = _file(tmp_path, MC, 0.2)
    loc = sweep(f, tmp_path / "loc", workers=1, progress=False, plots=False)
    dk = sweep(f, tmp_path / "dk", client=dask_client, progress=False, plots=False)
    _same(loc.table, dk.table)
    t = loc.table
    sc, spec = load_sweep_file(f)
    assert list(t["seed"]) == [flexpin.study.run_seed(7, i) for i in range(4)]
    assert np.allclose(t["applied.m_t"], 15000.0 * t["payload.mass:scale"], rtol=1e-12)
    assert np.allclose(t["applied.J_yy"], 515e3 * t["payload.inertia:scale"], rtol=1e-12)
    assert np.allclose(t["applied.c_x"], 75000.0, rtol=1e-12)  # first moment not swept: kept
    assert (t["controller.mu"] < 0.999).all() and t["controller.mu"].nunique() == 4
    # the first N draws of --runs are the first N of the full sweep, here through --scheduler ADDRESS
    part = sweep(f, tmp_path / "part", scheduler=dask_client.scheduler.address, runs=2, progress=False, plots=False)
    assert part.backend.startswith("Dask scheduler")
    _same(part.table, t.iloc[:2].reset_index(drop=True))


def test_search_finds_the_boundary_locally_and_on_dask(tmp_path, dask_client):
    f = _file(tmp_path, SEARCH, 1.6)
    loc = sweep(f, tmp_path / "loc", workers=1, progress=False)
    dk = sweep(f, tmp_path / "dk", client=dask_client, progress=False, plots=False)
    _same(loc.table, dk.table)
    b = loc.search["t"]
    assert b["found"] and b["width"] <= 3.0
    assert b["unstable"] < b["stable"]
    t = loc.table.set_index("trajectory.T")
    assert t.loc[b["stable"], "verdict"] == "stable" and t.loc[b["unstable"], "verdict"] == "unstable"
    # every run at T <= the unstable end diverged, every run at T >= the stable end did not
    assert (t[t.index <= b["unstable"]]["verdict"] == "unstable").all()
    assert (t[t.index >= b["stable"]]["verdict"] == "stable").all()
    assert json.loads((tmp_path / "loc" / "search.json").read_text())["t"]["stable"] == b["stable"]


def test_interrupted_sweep_keeps_finished_runs_and_resumes(tmp_path):
    f = _file(tmp_path, MC, 0.2)
    full = sweep(f, tmp_path / "full", workers=1, progress=False, plots=False)
    seen = []

    def stop_after_two(row):
        seen.append(row["run_id"])
        if len(seen) == 2:
            raise KeyboardInterrupt

    out = tmp_path / "cut"
    with pytest.raises(SweepInterrupted) as ei:
        sweep(f, out, workers=1, progress=False, on_run=stop_after_two)
    assert sorted(p.stem for p in (out / "runs").glob("*.json")) == seen
    assert ei.value.missing == ["t-0002", "t-0003"]
    assert len(flexpin.load_sweep(out)) == 2
    # without --resume the folder is refused; with it only the missing runs run
    with pytest.raises(flexpin.InputError, match="--out: .* already holds a sweep; give --resume"):
        sweep(f, out, workers=1, progress=False)
    res = sweep(f, out, workers=1, progress=False, plots=False, resume=True)
    assert res.ran == ["t-0002", "t-0003"]
    _same(res.table, full.table)
    again = sweep(f, out, workers=1, progress=False, plots=False, resume=True)
    assert again.ran == []


def test_cli_sweep_on_a_packaged_scenario(tmp_path, capsys):
    out = tmp_path / "mc"
    code = main(["sweep", "payload-montecarlo", "--out", str(out), "--runs", "2", "--t-final", "0.1", "--workers", "1"])
    assert code == 0, capsys.readouterr().err
    assert "2 runs" in capsys.readouterr().out
    t = flexpin.load_sweep(out)
    assert len(t) == 2 and (t["t_end"] == 0.1).all()
    assert (
        main(
            ["sweep", "payload-montecarlo", "--out", str(out), "--runs", "3", "--t-final", "0.1", "--resume", "--quiet"]
        )
        == 0
    )
    assert len(flexpin.load_sweep(out)) == 3


def test_search_extends_its_bracket_while_both_ends_agree(tmp_path):
    body = SEARCH.replace("low = 1.5", "low = 8.0").replace("tolerance = 3.0", "tolerance = 3.0\nextend_low = 3")
    f = _file(tmp_path, body, 1.6)
    res = sweep(f, tmp_path / "ext", workers=1, progress=False, plots=False)
    b = res.search["t"]
    t = res.table.set_index("trajectory.T")["verdict"]
    assert t[8.0] == "stable" and t[12.0] == "stable"  # the given bracket holds no boundary
    assert b["found"] and b["unstable"] < 8.0 and b["width"] <= 3.0
    assert 4.0 in t.index or 2.0 in t.index  # it was extended by halving the low end
    # every run's verdict agrees with the final bracket (the verdict is monotone in T here)
    assert (t[t.index <= b["unstable"]] == "unstable").all() and (t[t.index >= b["stable"]] == "stable").all()


def test_a_lost_pool_worker_keeps_the_finished_runs(tmp_path):
    import multiprocessing
    import os
    import signal

    f = _file(tmp_path, MC, 0.2)
    out = tmp_path / "lost"
    killed = []

    def kill_a_worker(row):
        if not killed:
            victim = multiprocessing.active_children()[0]
            os.kill(victim.pid, signal.SIGKILL)
            killed.append(victim.pid)

    with pytest.raises(flexpin.SweepIncomplete) as ei:
        sweep(f, out, workers=2, progress=False, plots=False, on_run=kill_a_worker)
    done = sorted(p.stem for p in (out / "runs").glob("*.json"))
    assert done and set(done).isdisjoint(ei.value.missing) and len(done) + len(ei.value.missing) == 4
    assert "rerun with --resume" in str(ei.value)
    res = sweep(f, out, workers=1, progress=False, plots=False, resume=True)
    assert sorted(res.ran) == sorted(ei.value.missing) and len(res.table) == 4


@pytest.mark.parametrize("name,n", [("boom-stiffness", 15), ("payload-boundary", 15)])
def test_the_other_packaged_sweeps_run(tmp_path, name, n):
    # 0.1 s runs: every verdict is stable, so the boundary search extends its bracket to the end
    out = tmp_path / name
    assert main(["sweep", name, "--out", str(out), "--t-final", "0.1", "--workers", "1", "--quiet"]) == 0
    t = flexpin.load_sweep(out)
    assert len(t) == n and (t["verdict"] == "stable").all()
