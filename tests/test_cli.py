"""`flexpin table2` and `flexpin table2 --json` through flexpin.cli.main."""

from __future__ import annotations

import json
import re

import pytest

from flexpin.cli import EXIT_OK, main
from flexpin.control.trajectory import TABLE2_PAPER, table2


@pytest.fixture(scope="module")
def model_values(paper_trajectory):
    return table2(paper_trajectory)


def test_table2_text(capsys, model_values):
    """12 rows, each |key| paper model unit; the model column is the library's value to 4 decimals."""
    assert main(["table2"]) == EXIT_OK
    out = capsys.readouterr().out
    assert "Table 2" in out
    rows = {}
    for line in out.splitlines():
        m = re.match(r"^\s*\|(\w+)\|\s+(\S+)\s+(\S+)\s+(\S+)\s*$", line)
        if m:
            rows[m.group(1)] = (float(m.group(2)), float(m.group(3)), m.group(4))
    assert set(rows) == set(TABLE2_PAPER)
    for k, (paper, model, unit) in rows.items():
        assert paper == TABLE2_PAPER[k][0] and unit == TABLE2_PAPER[k][1]
        assert model == pytest.approx(model_values[k], abs=0.5e-4)  # printed with 4 decimals


def test_table2_json(capsys, model_values):
    assert main(["table2", "--json"]) == EXIT_OK
    d = json.loads(capsys.readouterr().out)
    assert list(d) == list(TABLE2_PAPER)
    for k, row in d.items():
        assert row["paper"] == TABLE2_PAPER[k][0]
        assert row["unit"] == TABLE2_PAPER[k][1]
        assert row["model"] == pytest.approx(model_values[k], rel=1e-15)


def test_no_subcommand_is_a_usage_error(capsys):
    with pytest.raises(SystemExit) as e:
        main([])
    assert e.value.code == 2
    assert "usage" in capsys.readouterr().err


def test_the_console_script_is_main_in_a_frozen_heap():
    """The installed ``flexpin`` runs flexpin.cli:console: main's output and exit code, with the
    imports' objects frozen out of the collector (see console)."""
    import subprocess
    import sys
    from pathlib import Path

    pyproject = (Path(__file__).parents[1] / "pyproject.toml").read_text()  # (no tomllib on Python 3.10)
    assert re.search(r'^flexpin = "flexpin\.cli:console"$', pyproject, re.M)
    code = (
        "import gc, sys; sys.argv = ['flexpin', 'table2', '--json']; from flexpin.cli import console; "
        "rc = console(); print(gc.get_freeze_count() > 10000, file=sys.stderr); sys.exit(rc)"
    )
    p = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=120)
    assert p.returncode == EXIT_OK, p.stderr
    assert set(json.loads(p.stdout)) == set(TABLE2_PAPER)
    assert p.stderr.strip().endswith("True")


def test_compile_leaves_the_step_loop_cached(capsys):
    """``flexpin compile`` (the compilation the editable install runs): afterwards numba's cache
    holds the step loop, which is what a first ``flexpin reproduce`` checks before compiling."""
    from flexpin.experiment.warmup import step_loop_cached

    assert main(["compile"]) == EXIT_OK
    assert "numba's cache" in capsys.readouterr().out
    assert step_loop_cached()
