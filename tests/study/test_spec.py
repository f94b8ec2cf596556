"""The [sweep] table: every bad specification is a one-line error naming the field, exit code 2,
before anything runs; seeds, truncated distributions and physically valid payload draws."""

from __future__ import annotations

import math

import numpy as np
import pytest

import flexpin
from flexpin.cli import main
from flexpin.errors import InputError
from flexpin.study import load_sweep_file, parse_sweep, plan_runs, run_seed
from flexpin.study.spec import Distribution

BASE = """
name = "s"
t_final = 0.5
[controller]
kind = "adaptive"
"""


def _write(tmp_path, sweep: str, base: str = BASE):
    p = tmp_path / "s.toml"
    p.write_text(base + sweep)
    return p


def _grid(field, values):
    return f'[sweep]\nmode = "grid"\n[[sweep.parameters]]\nfield = "{field}"\nvalues = {values}\n'


def _mc(params: str, runs: int = 4):
    return f'[sweep]\nmode = "montecarlo"\nruns = {runs}\nseed = 3\n[[sweep.parameters]]\n{params}\n'


BAD = [
    (_grid("payload.mas", "[1.0]"), "sweep.parameters[0].field: unknown field 'payload.mas'; did you mean 'mass'?"),
    (_grid("payload.mass", "[]"), "sweep.parameters[0].values: empty"),
    (_grid("robot.flexible.link9.EI_y", "[1.0]"), "no flexible link 'link9'"),
    (_grid("name", '["a"]'), "cannot be swept"),
    (_grid("controller.mu", "[1.5]"), "controller.mu"),
    (
        _mc('field = "payload.mass"\ndistribution = "normal"\nmean = 1000.0\nstd = -1.0'),
        "sweep.parameters[0].std: must be > 0",
    ),
    (
        _mc('field = "payload.mass"\ndistribution = "normal"\nmean = 1000.0\nstd = 10.0\nlow = 5000.0\nhigh = 6000.0'),
        "sweep.parameters[0].low: the bounds [5000, 6000] exclude every draw",
    ),
    (
        _mc('field = "payload.mass"\ndistribution = "uniform"\nlow = 2.0\nhigh = 1.0'),
        "sweep.parameters[0].high: must be greater",
    ),
    (
        _mc('field = "payload.mass"\ndistribution = "uniform"\nlow = 1.0\nhigh = 2.0', runs=0),
        "sweep.runs: must be a whole number of runs > 0",
    ),
    (_mc('field = "payload.mass"\ndistribution = "gauss"\nlow = 1.0\nhigh = 2.0'), "sweep.parameters[0].distribution"),
    (_mc('field = "controller.mu"\ndistribution = "normal"\nmean = 0.99\nstd = 0.5'), "controller.mu: must be in"),
    (
        '[sweep]\nmode = "search"\n[[sweep.parameters]]\nfield = "payload.mass"\nlow = 10.0\nhigh = 20.0\ntolerance = 50.0\n',
        "tolerance",
    ),
    ('[sweep]\nmode = "spiral"\n', "sweep.mode"),
    (
        _mc('field = "payload.inertia"\ndistribution = "uniform"\nlow = 0.5\nhigh = 1.5'),
        "sweep.parameters[0].scale: payload.inertia is not one number",
    ),
]


@pytest.mark.parametrize("sweep,msg", BAD)
def test_bad_spec_exit_2_naming_the_field(tmp_path, capsys, sweep, msg):
    p = _write(tmp_path, sweep)
    out = tmp_path / "out"
    assert main(["sweep", str(p), "--out", str(out), "--quiet"]) == 2
    err = capsys.readouterr().err.strip()
    assert msg in err
    assert err.count("\n") == 0 and err.startswith("flexpin: error: ")
    assert not (out / "runs").exists()  # nothing ran


def test_runs_flag_zero_and_flexpin_run_of_a_sweep(tmp_path, capsys):
    p = _write(tmp_path, _mc('field = "payload.mass"\ndistribution = "uniform"\nlow = 1000.0\nhigh = 2000.0'))
    assert main(["sweep", str(p), "--out", str(tmp_path / "o"), "--runs", "0"]) == 2
    assert "--runs: must be a whole number" in capsys.readouterr().err
    assert main(["run", str(p), "--out", str(tmp_path / "o")]) == 2
    assert "sweep: a [sweep] table is run by `flexpin sweep" in capsys.readouterr().err


def test_seeds_do_not_depend_on_the_number_of_runs(tmp_path):
    p = _write(
        tmp_path, _mc('field = "payload.mass"\ndistribution = "lognormal"\nmedian = 1000.0\nsigma = 0.3', runs=6)
    )
    full = plan_runs(*load_sweep_file(p), check_model=False)
    first = plan_runs(*load_sweep_file(p, runs=3), check_model=False)
    assert [r.seed for r in first] == [r.seed for r in full[:3]]
    assert [r.values for r in first] == [r.values for r in full[:3]]
    assert len({r.seed for r in full}) == 6
    assert full[0].seed == run_seed(3, 0)
    # the value drawn is the value applied (and c_t, J_t scaled with m_t)
    for r in full:
        m = r.values["payload.mass"]
        assert r.scenario["payload"]["mass"] == m
        assert r.scenario["payload"]["first_moment"][0] == pytest.approx(75000.0 * m / 15000.0, rel=1e-12)


def test_truncated_distributions_against_their_cdf():
    rng = np.random.default_rng(0)
    u = rng.random(20000)
    d = Distribution("normal", low=0.0, high=1.0, mean=0.5, std=1.0)
    x = np.array([d.sample(v) for v in u])
    assert x.min() >= 0.0 and x.max() <= 1.0
    # a normal truncated symmetrically about its mean: mean 0.5, variance below the uniform's 1/12
    assert abs(x.mean() - 0.5) < 4 * math.sqrt(1 / 12 / len(x))
    ln = Distribution("lognormal", median=2.0, sigma=0.5)
    y = np.array([ln.sample(v) for v in u])
    assert abs(np.median(y) - 2.0) < 0.05  # the median of a log-normal
    assert abs(np.std(np.log(y)) - 0.5) < 0.01


def test_payload_draws_are_physical_bodies():
    sc, spec = load_sweep_file("payload-montecarlo", runs=40)
    plans = plan_runs(sc, spec, check_model=False)
    assert any(p.attempts > 1 for p in plans)  # some independent draws were not bodies and were redrawn
    for p in plans:
        pl = p.scenario["payload"]
        m, c, J = pl["mass"], np.array(pl["first_moment"]), np.array(pl["inertia"])
        f = p.values
        assert m == pytest.approx(15000.0 * f["payload.mass:scale"], rel=1e-12)
        assert c[0] == pytest.approx(75000.0 * f["payload.first_moment:scale"], rel=1e-12)
        assert J[1, 1] == pytest.approx(515e3 * f["payload.inertia:scale"], rel=1e-12)
        r = c / m
        Jc = J - m * (np.dot(r, r) * np.eye(3) - np.outer(r, r))  # about the centre of mass
        ev = np.linalg.eigvalsh(Jc)
        assert ev.min() > 0
        assert ev[2] <= ev[0] + ev[1] + 1e-9 * ev[2]  # triangle inequality of the principal moments
        assert all(0.5 <= v <= 1.5 for v in f.values())


def test_parse_sweep_direct_errors():
    with pytest.raises(InputError, match=r"sweep.parameters: a search bisects exactly one field"):
        parse_sweep(
            {
                "mode": "search",
                "parameters": [
                    {"field": "payload.mass", "low": 1.0, "high": 9.0, "tolerance": 1.0},
                    {"field": "controller.mu", "low": 0.1, "high": 0.9, "tolerance": 0.1},
                ],
            }
        )
    with pytest.raises(InputError, match=r"sweep.parameters\[1\].field: 'payload.mass' is swept twice"):
        parse_sweep({"mode": "grid", "parameters": [{"field": "payload.mass", "values": [1.0]}] * 2})
    assert flexpin.load_sweep is not None
