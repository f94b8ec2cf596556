"""The paper's numerical example (§4) and its report.

* :mod:`.cases` — :func:`run_case`: one run of the truth model under one of the three μ-tip laws,
  with the paper's defaults, and its files (:func:`write_case`);
* :mod:`.prescribed_case` — :func:`run_prescribed`: the joints along a path, the booms' response
  and the torques it needs, with the signals and files of a case;
* :mod:`.summary` — RMS and maximum tip errors, ratios, the paper's claims checked;
* :mod:`.diagnostics` — eq. (30) as printed, the true Jacobian, the rigid arm, the booms' compliance;
* :mod:`.reproduce` — :func:`reproduce`: the whole §4 in parallel processes, ``flexpin reproduce``;
* :mod:`.plots`, :mod:`.report` — Figs. 4–8 and ``report.md``.
"""

from .cases import COORDS, PAPER_CASES, PAPER_CLAIMS, SWEEP_MASSES, case_name, case_signals, run_case, write_case
from .prescribed_case import run_prescribed
from .diagnostics import DIAGNOSTICS, feedforward_wrench_error, run_diagnostic, static_tip_compliance
from .reproduction import add_cli, reproduce, unstable_unexpected
from .summary import case_summary, summarize

__all__ = [
    "COORDS",
    "PAPER_CASES",
    "PAPER_CLAIMS",
    "SWEEP_MASSES",
    "case_name",
    "case_signals",
    "run_case",
    "run_prescribed",
    "write_case",
    "DIAGNOSTICS",
    "feedforward_wrench_error",
    "run_diagnostic",
    "static_tip_compliance",
    "add_cli",
    "reproduce",
    "unstable_unexpected",
    "case_summary",
    "summarize",
]
