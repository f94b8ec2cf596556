"""The "Digital control" section says what the runs measured, and only that."""

from __future__ import annotations

import pytest

import flexpin
from flexpin.experiment.digital_rates import digital_rate_study, section_markdown


def _run(rate, status, t_final=30.0, rms=0.01, t_end=None):
    return dict(
        controller="pd",
        rate=rate,
        t_final=t_final,
        status=status,
        t_end=t_final if t_end is None else t_end,
        message="",
        rms_position_m=rms,
        max_position_error_m=2 * rms,
    )


def _study(boundary, confirmed_rms, cont_rms, screened=None):
    return {
        "pd": dict(
            boundary_hz=boundary,
            screened_hz=screened if screened is not None else boundary,
            confirmed=_run(boundary, "ok", rms=confirmed_rms) if boundary else None,
            screening=[],
            tracking=[_run(5000.0, "ok", rms=0.0123), _run(1000.0, "diverged", t_final=2.0, t_end=0.0187)],
            continuous=_run(None, "ok", rms=cont_rms),
        )
    }


def test_the_section_reports_the_measured_boundary_and_errors():
    text = section_markdown(_study(2862.2, 0.0150, 0.0120))
    assert "stable from 2,862 Hz (T = 349 µs)" in text
    assert "15.0 mm against 12.0 mm for the continuous law (1.25x)" in text
    assert "| pd | 12.0 mm | 12.3 mm | diverges at 0.0187 s |" in text
    assert "The most demanding law needs 2,862 Hz; none is stable at 1,000 Hz." in text


def test_no_boundary_is_said_so():
    text = section_markdown(_study(None, None, 0.012))
    assert "no rate up to 40 kHz survives the screening run" in text
    assert "stable from" not in text
    st = _study(None, None, 0.012, screened=3300.0)
    st["pd"]["confirmed"] = _run(31000.0, "diverged", t_end=2.87)
    text = section_markdown(st)
    assert "survives the screening run from 3,300 Hz, but no rate up to 31,000 Hz kept it stable" in text
    assert "diverges at 2.87 s" in text


def test_a_boundary_above_the_screened_one_is_explained():
    text = section_markdown(_study(4190.6, 0.37, 0.37, screened=2862.2))
    assert "stable from 4,191 Hz" in text and "the screening run survives from 2,862 Hz" in text


def test_bad_study_arguments_are_refused():
    with pytest.raises(flexpin.InputError, match="controllers: 'lqr'"):
        digital_rate_study(["lqr"])
    with pytest.raises(flexpin.InputError, match="rates: give one or more rates > 0 Hz"):
        digital_rate_study(["pd"], rates=[0.0])
