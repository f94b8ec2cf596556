"""The results table of a sweep: the per-run records → ``runs.parquet`` and ``runs.csv`` (one row
per run), and :func:`load_sweep` back into a pandas DataFrame."""

from __future__ import annotations

import io
import json
from pathlib import Path

from ..errors import InputError
from ..sim.files import atomic_write_bytes, atomic_write_text
from .execute import METRIC_COLUMNS

__all__ = ["load_sweep", "load_records", "write_table"]

_ID_COLUMNS = ("run_id", "case", "index", "seed", "attempts")


def load_records(out) -> dict:
    """The finished runs' records in a sweep folder, by run id (unreadable ones are skipped:
    a record is written atomically, so a partial one is never there)."""
    d = Path(out) / "runs"
    recs = {}
    if not d.is_dir():
        return recs
    for p in sorted(d.glob("*.json")):
        try:
            r = json.loads(p.read_text())
        except (OSError, ValueError):
            continue
        if isinstance(r, dict) and "run_id" in r:
            recs[r["run_id"]] = r
    return recs


def _frame(rows: list):
    import pandas as pd

    df = pd.DataFrame.from_records(rows)
    if not len(df):
        return pd.DataFrame(columns=list(_ID_COLUMNS) + list(METRIC_COLUMNS))
    metric = [c for c in METRIC_COLUMNS if c in df.columns]
    first = [c for c in _ID_COLUMNS if c in df.columns]
    applied = sorted(c for c in df.columns if c.startswith("applied."))
    given = [c for c in df.columns if c not in first + metric + applied]
    df = df[first + given + applied + metric]
    for c in ("diverged_at",) + tuple(c for c in metric if c.startswith(("rms", "max"))):
        if c in df.columns:
            df[c] = df[c].astype(float)
    return df


def write_table(out, rows: list):
    """Write ``runs.parquet`` and ``runs.csv`` (atomically) from the records ``rows``; returns the
    DataFrame.  Columns: run_id, case, index, seed, attempts, the values given (one per
    parameter; ``field:scale`` for a factor), the values applied (read back from each run), then
    verdict, status, divergence time, RMS/max tip errors per coordinate, wall time and message."""
    df = _frame(rows)
    out = Path(out)
    buf = io.BytesIO()
    df.to_parquet(buf, engine="pyarrow", index=False)
    atomic_write_bytes(out / "runs.parquet", buf.getvalue())
    atomic_write_text(out / "runs.csv", df.to_csv(index=False))
    return df


def load_sweep(path):
    """The results table of a sweep folder as a pandas DataFrame (one row per run).

    Parameters
    ----------
    path : path
        The sweep's ``--out`` folder (or its ``runs.parquet`` / ``runs.csv``).  A folder whose
        table was not written yet (an interrupted sweep) gives the table of its run records.

    Returns
    -------
    pandas.DataFrame
    """
    import pandas as pd

    p = Path(path).expanduser()
    if p.is_file():
        return pd.read_parquet(p) if p.suffix == ".parquet" else pd.read_csv(p)
    if not p.is_dir():
        raise InputError(f"path: {p} is not a sweep folder (no such folder)")
    if (p / "runs.parquet").is_file():
        return pd.read_parquet(p / "runs.parquet")
    if (p / "runs.csv").is_file():
        return pd.read_csv(p / "runs.csv")
    recs = load_records(p)
    if not recs and not (p / "sweep.json").is_file():
        raise InputError(f"path: {p} is not a sweep folder (no runs.parquet, runs.csv or runs/)")
    return _frame(sorted(recs.values(), key=lambda r: (r["case"], r["index"])))
