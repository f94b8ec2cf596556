"""Faults during a run: divergence, integrator failure, Ctrl-C / SIGTERM.

A diverged or failed run keeps its data up to the last good time and exits 1; an interrupted run
leaves complete files or none and says which.  The plumbing is tested with a fake run_case; the
real controllers are exercised on a short horizon when flexpin.experiment exists.
"""

from __future__ import annotations

import signal
import subprocess
import sys
import textwrap
import time
from pathlib import Path

import numpy as np
import pytest

import flexpin
from flexpin import load_result
from flexpin.cli import main
from flexpin.errors import SimulationDiverged

import _scenario_fakes as fakes

TESTS = Path(__file__).resolve().parents[1]  # (where _scenario_fakes.py lives)


@pytest.fixture
def fake(monkeypatch):
    return fakes.install(monkeypatch)


def _files(d: Path) -> list[str]:
    return sorted(p.name for p in d.iterdir()) if d.exists() else []


def test_divergence_keeps_data_and_exits_1(tmp_path, capsys, fake):
    fake.behaviour = lambda kw: fakes.fake_result(
        kw["arm"],
        12.3,
        "diverged",
        "diverged at t = 12.3 s: parameter estimates exceeded 1e3 x their scale",
        name=kw["name"],
    )
    out = tmp_path / "out"
    code = main(["run", "--controller", "adaptive", "--payload-mass", "375", "--out", str(out), "--quiet"])
    cap = capsys.readouterr()
    assert code == 1
    assert "adaptive_375kg: UNSTABLE (diverged at t = 12.3 s" in cap.out
    assert "data up to t = 12.3 s kept" in cap.out
    assert _files(out) == ["adaptive_375kg.npz", "adaptive_375kg_errors.csv"]
    r = load_result(out / "adaptive_375kg.npz")
    assert r.status == "diverged" and r.t_end == pytest.approx(12.3)
    assert r.t[-1] == pytest.approx(12.3)
    assert r.meta["scenario"]["payload"]["mass"] == 375.0
    # the paper's payload scaled linearly: c_t and J_t by 375/15000
    assert fake.calls[0]["payload"].first_moment[0] == pytest.approx(75000.0 * 375 / 15000)


def test_integrator_failure_reports_last_good_time(tmp_path, capsys, fake):
    fake.behaviour = lambda kw: fakes.fake_result(
        kw["arm"], 3.1, "failed", "integrator failed at t = 3.1 s: step size fell below the minimum", name=kw["name"]
    )
    out = tmp_path / "out"
    code = main(["run", "--controller", "fixed", "--out", str(out), "--quiet"])
    cap = capsys.readouterr()
    assert code == 1
    assert "fixed_15000kg: FAILED (integrator failed at t = 3.1 s" in cap.out
    assert "last good time t = 3.1 s" in cap.out
    assert load_result(out / "fixed_15000kg.npz").status == "failed"


def test_run_case_raising_divergence_exits_1(tmp_path, capsys, fake):
    def raise_(kw):
        raise SimulationDiverged("estimates diverged", 4.5)

    fake.behaviour = raise_
    out = tmp_path / "out"
    code = main(["run", "--controller", "adaptive", "--out", str(out), "--quiet"])
    err = capsys.readouterr().err
    assert code == 1 and "UNSTABLE" in err and "t = 4.5 s" in err and err.count("\n") == 1
    assert _files(out) == []


def test_sweep_runs_every_case_and_exits_1_when_one_diverges(tmp_path, capsys, fake):
    def behave(kw):
        m = kw["payload"].mass
        if m < 1000:
            return fakes.fake_result(kw["arm"], 8.0, "diverged", "diverged at t = 8 s: estimates", name=kw["name"])
        return fakes.fake_result(kw["arm"], 1.0, name=kw["name"])

    fake.behaviour = behave
    out = tmp_path / "out"
    code = main(["run", "payload-sweep", "--out", str(out), "--quiet", "--t-final", "1"])
    cap = capsys.readouterr()
    assert code == 1
    assert [c["payload"].mass for c in fake.calls] == [15000.0, 1500.0, 375.0]
    assert {c["controller"] for c in fake.calls} == {"adaptive"}
    assert "adaptive_15000kg: ok" in cap.out and "adaptive_375kg: UNSTABLE" in cap.out
    assert _files(out) == sorted(f"adaptive_{m}kg{s}" for m in (15000, 1500, 375) for s in (".npz", "_errors.csv"))


# ---------------------------------------------------------------------------- signals
_DRIVER = textwrap.dedent("""
    import importlib, sys, time, types, os, signal
    sys.path.insert(0, {tests!r})
    import _scenario_fakes as fakes

    class MP:  # a minimal monkeypatch for a child process
        def setitem(self, d, k, v): d[k] = v
        def setattr(self, o, k, v, raising=True): setattr(o, k, v)

    fake = fakes.install(MP())
    mode = {mode!r}

    def slow(kw):
        print("running", flush=True)
        t0 = time.time()
        while time.time() - t0 < 60:
            time.sleep(0.01)
        raise SystemExit("not interrupted")

    if mode == "during-run":
        fake.behaviour = slow
    else:  # the signal arrives between the two files of write_case
        orig = fake.write_case
        def write_case(result, out_dir, name):
            from pathlib import Path
            from flexpin.sim.files import atomic_write_text
            from flexpin.sim.result import save_result
            npz = save_result(result, Path(out_dir) / (name + ".npz"))
            os.kill(os.getpid(), {signum})
            time.sleep(0.2)
            csv = atomic_write_text(Path(out_dir) / (name + "_errors.csv"), "t\\n0\\n")
            return {{"npz": npz, "csv": csv}}
        fake.write_case = write_case
        import flexpin.experiment.cases as ex
        ex.write_case = write_case

    from flexpin.cli import main
    sys.exit(main(["run", "--controller", "adaptive", "--t-final", "1", "--out", {out!r}, "--quiet"]))
""")


def _driver(tmp_path, mode, signum=signal.SIGTERM):
    out = tmp_path / "out"
    code = _DRIVER.format(tests=str(TESTS), mode=mode, out=str(out), signum=int(signum))
    p = subprocess.Popen([sys.executable, "-c", code], stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    return p, out


@pytest.mark.parametrize("signum, exit_code", [(signal.SIGTERM, 143), (signal.SIGINT, 130)])
def test_signal_during_run_writes_nothing(tmp_path, signum, exit_code):
    p, out = _driver(tmp_path, "during-run")
    try:
        line = p.stdout.readline()  # wait on the condition "the run has started"
        assert line.strip() == "running", (line, p.stderr.read() if p.poll() is not None else "")
        p.send_signal(signum)
        stdout, stderr = p.communicate(timeout=60)
    finally:
        if p.poll() is None:
            p.kill()
    assert p.returncode == exit_code, stderr
    name = signal.Signals(signum).name
    assert (
        f"interrupted by {name} while running case 'adaptive_15000kg': no file written for it; no files written"
        in stderr
    )
    assert stderr.strip().count("\n") == 0, stderr
    assert _files(out) == []  # no result and no temporary file either


def test_sigterm_while_writing_completes_the_files(tmp_path):
    p, out = _driver(tmp_path, "during-write")
    try:
        stdout, stderr = p.communicate(timeout=120)
    finally:
        if p.poll() is None:
            p.kill()
    assert p.returncode == 143, stderr
    assert "interrupted by SIGTERM after the files of case 'adaptive_15000kg' were written" in stderr
    assert _files(out) == ["adaptive_15000kg.npz", "adaptive_15000kg_errors.csv"]  # both complete, no temp file
    assert load_result(out / "adaptive_15000kg.npz").status == "ok"
    assert (out / "adaptive_15000kg_errors.csv").read_text() == "t\n0\n"


def test_api_interrupt_lists_complete_files(tmp_path, monkeypatch, fake):
    """flexpin.run raises RunInterrupted naming the files of earlier sweep cases."""
    import flexpin.scenario as S

    def behave(kw):
        if kw["payload"].mass < 1000:
            raise KeyboardInterrupt
        return fakes.fake_result(kw["arm"], 1.0, name=kw["name"])

    fake.behaviour = behave
    sc = S.load_scenario("payload-sweep", {"t_final": 1.0})
    with pytest.raises(S.RunInterrupted) as ei:
        S.run(sc, out=tmp_path)
    e = ei.value
    assert e.case == "adaptive_375kg" and not e.during_write
    assert sorted(p.name for p in e.written) == sorted(
        f"adaptive_{m}kg{s}" for m in (15000, 1500) for s in (".npz", "_errors.csv")
    )
    assert len(e.results) == 2
    assert "while running case 'adaptive_375kg': no file written for it; complete files:" in str(e)
    assert _files(tmp_path) == sorted(p.name for p in e.written)
    assert signal.getsignal(signal.SIGTERM) is signal.SIG_DFL or callable(signal.getsignal(signal.SIGTERM))


# ---------------------------------------------------------------------------- the real controllers
needs_experiment = pytest.mark.skipif(not fakes.has_experiment(), reason="flexpin.experiment not written yet")


@needs_experiment
def test_real_short_run_end_to_end(tmp_path, capsys):
    out = tmp_path / "out"
    t0 = time.perf_counter()
    code = main(["run", "--controller", "adaptive", "--t-final", "0.5", "--out", str(out), "--quiet"])
    cap = capsys.readouterr()
    assert code == 0, cap.err
    assert "adaptive_15000kg: ok, t = 0.5 s" in cap.out
    r = load_result(out / "adaptive_15000kg.npz")
    assert r.status == "ok" and r.t[-1] == pytest.approx(0.5)
    assert np.all(np.isfinite(r.q))
    assert (out / "adaptive_15000kg_errors.csv").is_file()
    assert r.meta["scenario"]["controller"]["kind"] == "adaptive"
    assert time.perf_counter() - t0 < 300


@needs_experiment
def test_real_scenario_file_same_path_as_flags(tmp_path, capsys):
    """`run paper --controller pd --t-final 0.2` and the flags-only form give the same result."""
    a, b = tmp_path / "a", tmp_path / "b"
    assert main(["run", "paper", "--controller", "pd", "--t-final", "0.2", "--out", str(a), "--quiet"]) == 0
    assert main(["run", "--controller", "pd", "--t-final", "0.2", "--out", str(b), "--quiet"]) == 0
    capsys.readouterr()
    ra, rb = load_result(a / "paper_pd_15000kg.npz"), load_result(b / "pd_15000kg.npz")
    np.testing.assert_allclose(ra.q, rb.q, rtol=1e-12, atol=1e-14)
    np.testing.assert_allclose(ra.tau, rb.tau, rtol=1e-12, atol=1e-9)


@needs_experiment
@pytest.mark.slow
def test_real_divergence_stops_keeps_data_exits_1(tmp_path, capsys):
    """The adaptive law at 375 kg with the paper's Γ scaled up 10⁷ blows up within 0.6 s (the
    paper's own 375 kg case diverges at t ≈ 19 s, too long for a test): the run stops at the
    first bound exceeded, keeps its data and exits 1."""
    from flexpin.control import PaperGains
    from flexpin.control.trajectory import CycloidalTrajectory

    p = flexpin.Payload.paper().scaled(375.0)
    G = np.diag(PaperGains.design(p, CycloidalTrajectory.paper(flexpin.srms(flexible=False).rigid)).Gamma)
    f = tmp_path / "blowup.toml"
    f.write_text(
        f"t_final = 1.0\n[payload]\nmass = 375.0\n[controller]\nGamma = {[float(g) * 1e7 for g in G]}\n"
        f"[integrator]\nrtol = 1e-4\n"
    )
    out = tmp_path / "out"
    code = main(["run", str(f), "--out", str(out), "--quiet"])
    cap = capsys.readouterr()
    assert code == 1, cap.err
    assert "blowup: UNSTABLE (diverged at t = " in cap.out and "parameter estimate" in cap.out
    r = load_result(out / "blowup.npz")
    assert r.status == "diverged" and 0.1 < r.t_end < 1.0
    assert r.t[-1] <= r.t_end + 1e-12 and np.all(np.isfinite(r.z))
    assert (out / "blowup_errors.csv").is_file()
