"""The bisection search of a sweep: the boundary of the verdict (stable or not) on one field.

Every case is searched at once: the two ends of its bracket first, then — while both ends have
the same verdict and ``extend_low``/``extend_high`` allow — a new end beyond the old one, then
one midpoint per case and round until the bracket is no wider than the tolerance.  The points
depend only on the verdicts, never on the number of workers, so the table is the same on one
process, a pool or a cluster.
"""

from __future__ import annotations

from .backends import RunLost
from .plan import search_run
from .spec import SweepSpec

__all__ = ["run_search", "extended"]


def _stable(row: dict) -> bool:
    return row.get("verdict") == "stable"


def extended(lo: float, hi: float, side: str) -> tuple[float, float]:
    """The bracket grown once: downwards (``side="low"``: the low end halves when it is > 0,
    else moves down by the width) or upwards (the high end doubles when > 0, else moves up by the
    width); the old end becomes the other end."""
    w = hi - lo
    if side == "low":
        return (0.5 * lo if lo > 0 else lo - w), lo
    return hi, (2.0 * hi if hi > 0 else hi + w)


def run_search(backend, spec: SweepSpec, cases: list, source, records: dict, finished, lost: list, state) -> dict:
    """Run the search of every case; returns, per case, what :func:`_bracket` says.

    ``finished(plan, row)`` writes a run's record; ``records`` holds those on disk already (a run
    found there with the same value is not run again: ``--resume``).
    """
    p = spec.parameters[0]
    full = dict(cases)
    st = {
        case: dict(lo=p.low, hi=p.high, v_lo=None, v_hi=None, k=0, ext_lo=p.extend_low, ext_hi=p.extend_high, rows=[])
        for case, _ in cases
    }
    st_done: dict = {}
    pending: dict = {}
    ready: list = []  # (case, role, row) of runs found on disk

    def want(case: str, role: str, value: float) -> None:
        s = st[case]
        plan = search_run((case, full[case]), spec, s["k"], value, source)
        s["k"] += 1
        rec = records.get(plan.run_id)
        if rec is not None and plan.matches(rec):
            if state["bar"] is not None:
                state["bar"].update(1)
            ready.append((case, role, rec))
        else:
            pending[backend.submit(plan)] = (case, role, plan)

    def settle(case: str, role: str, row: dict) -> None:
        s = st[case]
        s["rows"].append(row)
        v = row[p.column]
        if role == "lo":
            s["v_lo"] = row["verdict"]
        elif role == "hi":
            s["v_hi"] = row["verdict"]
        elif _stable(row) == (s["v_lo"] == "stable"):
            s["lo"] = v
        else:
            s["hi"] = v

    def step(case: str) -> None:
        """The next run of a case whose earlier runs are all in."""
        s = st[case]
        if s["v_lo"] is None or s["v_hi"] is None:
            return
        if (s["v_lo"] == "stable") == (s["v_hi"] == "stable"):
            for side in ("low", "high"):
                if s["ext_" + side[:2]] > 0:
                    s["ext_" + side[:2]] -= 1
                    lo, hi = extended(s["lo"], s["hi"], side)
                    if side == "low":
                        s["lo"], s["hi"], s["v_hi"], s["v_lo"] = lo, hi, s["v_lo"], None
                        want(case, "lo", lo)
                    else:
                        s["lo"], s["hi"], s["v_lo"], s["v_hi"] = lo, hi, s["v_hi"], None
                        want(case, "hi", hi)
                    return
            st_done[case] = True
        elif s["hi"] - s["lo"] <= p.tolerance:
            st_done[case] = True
        else:
            want(case, "mid", 0.5 * (s["lo"] + s["hi"]))
        if case in st_done and state["bar"] is not None:
            state["bar"].total -= spec.n_points() - len(s["rows"])
            state["bar"].refresh()

    for case, _ in cases:
        want(case, "lo", p.low)
        want(case, "hi", p.high)
    while True:
        while ready:
            case, role, row = ready.pop(0)
            settle(case, role, row)
        for case in st:
            busy = any(c == case for c, _, _ in pending.values()) or any(c == case for c, _, _ in ready)
            if case not in st_done and not busy:
                step(case)
        if ready:
            continue
        if not pending:
            break
        for fut, row in backend.wait(set(pending), 0.25):
            case, role, plan = pending.pop(fut)
            if isinstance(row, RunLost):
                lost.append(plan.run_id)
                st_done[case] = True
                continue
            finished(plan, row)
            ready.append((case, role, records[plan.run_id]))
    return {
        case: _bracket(s, p, case in st_done and not any(r for r in lost if r.startswith(case + "-")))
        for case, s in st.items()
    }


def _bracket(s: dict, p, complete: bool) -> dict:
    if not complete or s["v_lo"] is None or s["v_hi"] is None:
        return dict(found=False, reason="incomplete", field=p.field)
    base = dict(field=p.field, low=s["lo"], high=s["hi"], runs=len(s["rows"]), tolerance=p.tolerance)
    if (s["v_lo"] == "stable") == (s["v_hi"] == "stable"):
        return dict(base, found=False, reason=f"{s['v_lo']} at both ends", low_verdict=s["v_lo"])
    stable_lo = s["v_lo"] == "stable"
    return dict(
        base,
        found=s["hi"] - s["lo"] <= p.tolerance,
        stable=s["lo"] if stable_lo else s["hi"],
        unstable=s["hi"] if stable_lo else s["lo"],
        width=s["hi"] - s["lo"],
        low_verdict=s["v_lo"],
        high_verdict=s["v_hi"],
    )
