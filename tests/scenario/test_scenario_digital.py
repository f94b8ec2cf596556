"""Scenario files with ``[controller.digital]``: the law run as a digital controller."""

from __future__ import annotations

import pytest

from flexpin.cli import main
from flexpin.errors import InputError
from flexpin.scenario import run, scenario_from_dict

DIGITAL = {"t_final": 0.05, "controller": {"kind": "fixed", "digital": {"rate": 20000.0, "seed": 3}}}


def test_a_digital_table_round_trips_and_runs(tmp_path):
    sc = scenario_from_dict({**DIGITAL, "name": "dig", "output": {"dir": str(tmp_path)}})
    loop = sc.controller.digital_loop()
    assert loop.rate == 20000.0 and loop.seed == 3
    assert scenario_from_dict(sc.to_dict()) == sc
    res = run(sc)
    assert res.ok
    assert res.stats["control_rate"] == 20000.0 and res.stats["n_samples"] == 1001  # 0 … 0.05 s
    assert res.meta["digital"]["rate"] == 20000.0
    assert (tmp_path / "dig.npz").is_file()


@pytest.mark.parametrize(
    "digital, match",
    [
        ({"seed": 1}, r"^controller\.digital\.rate: missing"),
        ({"rate": 0}, r"^controller\.digital\.rate: must be a finite rate > 0 Hz"),
        ({"rate": 100, "jitter": 1e-4}, r"^controller\.digital\.jitter: unknown key"),
        ({"rate": 100, "noise": {"q_e": 1e-3}}, r"^controller\.digital\.noise\.q_e: unknown signal"),
        ({"rate": 100, "torque_limit": -1}, r"^controller\.digital\.torque_limit"),
    ],
)
def test_bad_digital_tables_are_named(digital, match):
    with pytest.raises(InputError, match=match):
        scenario_from_dict({"controller": {"kind": "pd", "digital": digital}})


def test_flexpin_check_refuses_a_bad_digital_table(tmp_path):
    f = tmp_path / "bad.toml"
    f.write_text('[controller]\nkind = "pd"\n[controller.digital]\nrate = -5.0\n')
    assert main(["check", str(f)]) == 2
