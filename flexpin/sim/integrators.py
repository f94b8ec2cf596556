"""Stiff integrators for the closed loop.

:data:`RODAS4` — the 6-stage, order-4(3), L-stable, stiffly accurate Rosenbrock method RODAS4
of Hairer & Wanner (*Solving ODEs II*, §IV.7; coefficients as tabulated there).  A Rosenbrock
method is *linearly* implicit: each step solves six linear systems with one matrix
G = 1/(hγ) − J, J the exact Jacobian at the step start, and needs no Newton iteration.
That suits flexpin's closed loop, whose stiff part (undamped stretch modes near 3 000 rad/s,
controller poles near −10⁴ s⁻¹) is strongly configuration dependent: scipy's Radau spends most
of its time in simplified-Newton iterations that contract slowly (measured rate ≈ 0.7) and
are abandoned in more than half of its steps.

Output between steps uses the method's own continuous extension of order 3 (from the stages).

:class:`Rosenbrock` runs any tableau in that form; :data:`ROS4` (L-stable, 3 f-evaluations per
step instead of 6) is the alternative that was measured and rejected: on the paper's
fixed-parameter run it needs 4 094 steps where RODAS4 needs 1 729 (rtol 1e-6), and is slower
overall (``simulate(..., method="ros4")``).  :data:`RODAS5P` (order 5, 8 stages) was measured too:
2 102 steps on that run at rtol 1e-6 and 1 462 at 4e-6 (RMS figures within 2.6e-4 of the
reference, where RODAS4 needs 1 142 steps for 4.9e-4) — no gain for 8/6 of the work per step
(``method="rodas5p"``).
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from .._kernels.layouts import STALL_FRACTION, STALL_STEPS
from ..control.base import DT_REL

#: cos ψ2 below which a run whose step size collapsed or stalled is explained by the nearby 3-2-1
#: Euler singularity (S⁻¹ ~ 1/cos ψ2 = 20 there)
STALL_NEAR_EULER = 0.05

# RODAS4 (Hairer & Wanner), in the form  G K_i = f(t + α_i h, y + Σ a_ij K_j) + Σ (c_ij/h) K_j
# + h γ_i ∂f/∂t,  y₁ = y + Σ m_j K_j,  error estimate K_6.
_GAMMA = 0.25
_ALPHA = np.array([0.0, 0.386, 0.210, 0.630, 1.0, 1.0])
_GAMMA_I = np.array([0.25, -0.1043, 0.1035, -0.3620000000000023e-01, 0.0, 0.0])
_A = np.zeros((6, 6))
_C = np.zeros((6, 6))
_a = [
    1.544,
    0.9466785280815826,
    0.2557011698983284,
    3.314825187068521,
    2.896124015972201,
    0.9986419139977817,
    1.221224509226641,
    6.019134481288629,
    12.53708332932087,
    -0.6878860361058950,
    1.221224509226641,
    6.019134481288629,
    12.53708332932087,
    -0.6878860361058950,
    1.0,
]
_c = [
    -5.6688,
    -2.430093356833875,
    -0.2063599157091915,
    -0.1073529058151375,
    -9.594562251023355,
    -20.47028614809616,
    7.496443313967647,
    -10.24680431464352,
    -33.99990352819905,
    11.70890893206160,
    8.083246795921522,
    -7.981132988064893,
    -31.52159432874371,
    16.31930543123136,
    -6.058818238834054,
]
_k = 0
for _i in range(1, 6):
    for _j in range(_i):
        _A[_i, _j] = _a[_k]
        _C[_i, _j] = _c[_k]
        _k += 1
_M = np.array([1.221224509226641, 6.019134481288629, 12.53708332932087, -0.6878860361058950, 1.0, 1.0])
# continuous extension of order 3 (Hairer & Wanner, rodas.f):
# y(t₀ + s h) = (1 − s) y₀ + s [y₁ + (1 − s)(D₂·K + s D₃·K)]
_D2 = np.array([10.12623508344586, -7.487995877610167, -34.80091861555747, -7.992771707568823, 1.025137723295662, 0.0])
_D3 = np.array([-0.6762803392801253, 6.087714651680015, 16.43084320892478, 24.76722511418386, -6.594389125716872, 0.0])


@dataclass(frozen=True)
class RosenbrockTableau:
    """Coefficients of a Rosenbrock method in Hairer & Wanner's form (see the module docstring).

    ``new_f[i]`` False: stage i has the same argument as stage i−1 and reuses its f.
    ``E``: error estimate Σ E_i K_i.  ``H``: rows of the continuous extension
    y(t₀ + s h) = (1 − s) y₀ + s [y₁ + (1 − s)(H₁·K + s (H₂·K + s (…)))] (None: cubic Hermite).
    """

    name: str
    gamma: float
    alpha: np.ndarray
    gamma_i: np.ndarray
    A: np.ndarray
    C: np.ndarray
    M: np.ndarray
    E: np.ndarray
    new_f: tuple
    H: np.ndarray | None = None
    order: int = 4


def _lower(vals, s):
    L = np.zeros((s, s))
    k = 0
    for i in range(1, s):
        for j in range(i):
            L[i, j] = vals[k]
            k += 1
    return L


RODAS4 = RosenbrockTableau(
    "RODAS4",
    _GAMMA,
    _ALPHA,
    _GAMMA_I,
    _A,
    _C,
    _M,
    np.array([0.0, 0.0, 0.0, 0.0, 0.0, 1.0]),
    (True,) * 6,
    np.vstack([_D2, _D3]),
)

_a5 = [
    3.0,
    2.849394379747939,
    0.45842242204463923,
    -6.954028509809101,
    2.489845061869568,
    -10.358996098473584,
    2.8029986275628964,
    0.5072464736228206,
    -0.3988312541770524,
    -0.04721187230404641,
]
_a6 = [-7.502846399306121, 2.561846144803919, -11.627539656261098, -0.18268767659942256, 0.030198172008377946]
_c5 = [
    -14.155112264123755,
    -17.97296035885952,
    -2.859693295451294,
    147.12150275711716,
    -1.41221402718213,
    71.68940251302358,
    165.43517024871676,
    -0.4592823456491126,
    42.90938336958603,
    -5.961986721573306,
    24.854864614690072,
    -3.0009227002832186,
    47.4931110020768,
    5.5814197821558125,
    -0.6610691825249471,
    30.91273214028599,
    -3.1208243349937974,
    77.79954646070892,
    34.28646028294783,
    -19.097331116725623,
    -28.087943162872662,
    37.80277123390563,
    -3.2571969029072276,
    112.26918849496327,
    66.9347231244047,
    -40.06618937091002,
    -54.66780262877968,
    -9.48861652309627,
]
#: Rodas5P (Steinebach 2023; coefficients as in OrdinaryDiffEq): order 5(4), 8 stages,
#: L-stable, stiffly accurate, order-4 dense output.
RODAS5P = RosenbrockTableau(
    "Rodas5P",
    0.21193756319429014,
    np.array([0.0, 0.6358126895828704, 0.4095798393397535, 0.9769306725060716, 0.4288403609558664, 1.0, 1.0, 1.0]),
    np.array(
        [
            0.21193756319429014,
            -0.42387512638858027,
            -0.3384627126235924,
            1.8046452872882734,
            2.325825639765069,
            0.0,
            0.0,
            0.0,
        ]
    ),
    _lower(_a5 + _a6 + _a6 + [1.0] + _a6 + [1.0, 1.0], 8),
    _lower(_c5, 8),
    np.array(_a6 + [1.0, 1.0, 1.0]),
    np.array([0.0] * 7 + [1.0]),
    (True,) * 8,
    np.array(
        [
            [
                25.948786856663858,
                -2.5579724845846235,
                10.433815404888879,
                -2.3679251022685204,
                0.524948541321073,
                1.1241088310450404,
                0.4272876194431874,
                -0.17202221070155493,
            ],
            [
                -9.91568850695171,
                -0.9689944594115154,
                3.0438037242978453,
                -24.495224566215796,
                20.176138334709044,
                15.98066361424651,
                -6.789040303419874,
                -6.710236069923372,
            ],
            [
                11.419903575922262,
                2.8879645146136994,
                72.92137995996029,
                80.12511834622643,
                -52.072871366152654,
                -59.78993625266729,
                -0.15582684282751913,
                4.883087185713722,
            ],
        ]
    ),
    order=5,
)

#: ROS4, the L-stable member (Hairer & Wanner, ros4.f method 5): order 4(3), 4 stages of which
#: the 4th reuses the 3rd's argument — 3 f-evaluations per step instead of RODAS4's 6; not
#: stiffly accurate, output by cubic Hermite.
ROS4 = RosenbrockTableau(
    "ROS4",
    0.57282,
    np.array([0.0, 1.14564, 0.65521686381559, 0.65521686381559]),
    np.array([0.57282, -1.769193891319233, 0.7592633437920482, -0.1049021087100450]),
    _lower([2.0, 1.867943637803922, 0.2344449711399156, 1.867943637803922, 0.2344449711399156, 0.0], 4),
    _lower(
        [
            -7.137615036412310,
            2.580708087951457,
            0.6515950076447975,
            -2.137148994382534,
            -0.3214669691237626,
            -0.6949742501781779,
        ],
        4,
    ),
    np.array([2.255570073418735, 0.2870493262186792, 0.4353179431840180, 1.093502252409163]),
    np.array([-0.2815431932141155, -0.07276199124938920, -0.1082196201495311, -1.093502252409163]),
    (True, True, True, False),
)


@dataclass(frozen=True)
class StepControl:
    """What sets the steps of a Rosenbrock integration, as :func:`flexpin.simulate` resolved it
    (passed together to the compiled step loop and to the digital loop's Python path).

    Attributes
    ----------
    tableau : RosenbrockTableau
    rtol : float
    atol : ndarray
        Per state.
    max_step : float
    filter_error : bool
        :class:`Rosenbrock`'s filtered error estimate.
    """

    tableau: RosenbrockTableau
    rtol: float
    atol: np.ndarray
    max_step: float
    filter_error: bool = False


@dataclass
class StepStats:
    """Work counters of one integration."""

    n_steps: int = 0
    n_rejected: int = 0
    nfev: int = 0
    njev: int = 0
    nlu: int = 0
    extra: dict = field(default_factory=dict)


class Rosenbrock:
    """Step-by-step Rosenbrock integrator with error control (the interface flexpin.simulate drives).

    Parameters
    ----------
    fun : callable ``fun(t, y) -> ydot``
    jac : callable ``jac(t, y) -> ∂f/∂y`` (exact: the method's order relies on it), or, with
        ``jac_gives_dfdt``, ``jac(t, y) -> (∂f/∂y, ∂f/∂t)``
    jac_gives_dfdt : bool
        False: ∂f/∂t is taken by a forward difference of ``fun`` (one evaluation per step).
    t0, y0 : initial time and state
    t_bound : final time
    rtol, atol : error tolerances (atol scalar or per component)
    h0 : first step (default 1e-4 · max(1, |t_bound − t0|))
    max_step : largest step
    tableau : RosenbrockTableau
        :data:`RODAS4` (default) or :data:`ROS4`.
    filter_error : bool
        Measure the error estimate e after the method's own damping, (I − hγJ)⁻¹ e (one more
        solve with the step's factors), instead of e itself.  Components the L-stable method
        damps (|hγλ| ≫ 1: the undamped high-frequency ripple of a flexible arm, left unresolved)
        then no longer set the step size; the smooth ones (|hγλ| ≪ 1) are measured as before.
        :func:`flexpin.simulate` turns it on with its default energy norm.
    """

    safety, fac_min, fac_max = 0.9, 0.2, 6.0

    def __init__(
        self,
        fun,
        jac,
        t0: float,
        y0,
        t_bound: float,
        rtol: float = 1e-6,
        atol=1e-6,
        h0: float | None = None,
        max_step: float = np.inf,
        jac_gives_dfdt: bool = False,
        tableau: RosenbrockTableau = RODAS4,
        filter_error: bool = False,
    ):
        self.tab = tableau
        self.filter_error = bool(filter_error)
        self.fun, self.jac = fun, jac
        self.jac_gives_dfdt = jac_gives_dfdt
        self.t = float(t0)
        self.y = np.array(y0, dtype=float)
        self.t_bound = float(t_bound)
        self.rtol = rtol
        self.atol = np.broadcast_to(np.asarray(atol, dtype=float), self.y.shape).copy()
        self.h = h0 if h0 is not None else 1e-4 * max(1.0, abs(t_bound - t0))
        self.max_step = max_step
        self.stats = StepStats()
        self.f = self._f(self.t, self.y)
        self.status = "running"
        self.t_old = self.y_old = self.f_old = None
        self._t0 = self.t
        self._mark = (self.t, 0)  # (time, accepted steps) at the start of the stall test's window

    def _f(self, t, y):
        self.stats.nfev += 1
        return self.fun(t, y)

    def step(self) -> None:
        """Advance by one accepted step (sets ``t``, ``y``, ``f``; ``t_old``… keep the previous end)."""
        t, y, f0 = self.t, self.y, self.f
        self.stats.njev += 1
        if self.jac_gives_dfdt:
            J, dfdt = self.jac(t, y)
        else:
            J = self.jac(t, y)
            # ∂f/∂t by a forward difference (one evaluation per step)
            dt = DT_REL * max(1.0, abs(t))
            dfdt = (self._f(t + dt, y) - f0) / dt
        reject_last = False
        while True:
            h = min(self.h, self.max_step, self.t_bound - t)
            y_new, err_norm, hk = self._attempt(t, y, f0, J, dfdt, h)
            fac = (
                min(self.fac_max, max(self.fac_min, self.safety / err_norm ** (1.0 / self.tab.order)))
                if np.isfinite(err_norm)
                else self.fac_min
            )
            self.stats.n_steps += 1
            if err_norm <= 1.0:
                self.t_old, self.y_old, self.f_old = t, y, f0
                self._hk = hk
                self.t = t + h
                self.y = y_new
                self.f = self._f(self.t, y_new)
                self.h = h * (min(fac, 1.0) if reject_last else fac)
                if self.t >= self.t_bound - 1e-14 * max(1.0, abs(self.t_bound)):
                    self.status = "finished"
                    return
                self._check_stall()
                return
            self.stats.n_rejected += 1
            # the size the error asks for, after a second rejection in a row too (as Hairer and
            # Wanner's RODAS, which cuts to a tenth only a rejected first step): a cut to h/10
            # there cost 11 % more attempts on the SRMS open-loop run (2788 against 2481)
            self.h = h * fac
            reject_last = True
            if self.h < 1e-14 * max(1.0, abs(t)):
                self.status = "failed"
                raise FloatingPointError(f"step size underflow at t = {t:.6g} s (h = {self.h:.3g} s)")

    def _check_stall(self) -> None:
        """Raise when :data:`STALL_STEPS` accepted steps advanced less than :data:`STALL_FRACTION` of
        the run (the step size collapsed without underflowing: the run would crawl on)."""
        accepted = self.stats.n_steps - self.stats.n_rejected
        t_mark, s_mark = self._mark
        if accepted - s_mark < STALL_STEPS:
            return
        if self.t - t_mark < STALL_FRACTION * (self.t_bound - self._t0):
            self.status = "failed"
            raise FloatingPointError(stall_message(self.h, self.t_bound - self._t0))
        self._mark = (self.t, accepted)

    def _attempt(self, t: float, y: np.ndarray, f0: np.ndarray, J: np.ndarray, dfdt: np.ndarray, h: float):
        """One attempted step of size h: (y_new, error norm, dense-output rows H K or None)."""
        n = y.size
        tab = self.tab
        ns = len(tab.M)
        K = np.empty((ns, n))
        G = -J
        G[np.arange(n), np.arange(n)] += 1.0 / (h * tab.gamma)
        # LAPACK getrf/getrs directly: scipy's lu_factor/lu_solve wrappers cost 4-6x more
        # than the factorisation of this 46 x 46 matrix
        from scipy.linalg.lapack import dgetrf as _getrf, dgetrs as _getrs  # (0.25 s to import: on use)

        lu, piv, info = _getrf(G, overwrite_a=True)
        if info > 0:
            raise np.linalg.LinAlgError(f"Rosenbrock matrix 1/(h gamma) - J is singular (h = {h:.3g} s)")
        self.stats.nlu += 1
        Fi = f0
        for i in range(ns):
            if i > 0 and tab.new_f[i]:
                Fi = self._f(t + tab.alpha[i] * h, y + tab.A[i, :i] @ K[:i])
            # (new arrays: fun's return value is never modified in place)
            rhs = Fi + (tab.C[i, :i] / h) @ K[:i] if i else Fi.copy()
            if tab.gamma_i[i]:
                rhs += (h * tab.gamma_i[i]) * dfdt
            K[i] = _getrs(lu, piv, rhs)[0]
        y_new = y + tab.M @ K
        scale = self.atol + self.rtol * np.maximum(np.abs(y), np.abs(y_new))
        e = tab.E @ K
        if self.filter_error:  # (I − hγJ)⁻¹ e = (1/(hγ)) G⁻¹ e
            e = _getrs(lu, piv, e)[0] / (h * tab.gamma)
        err = e / scale
        err_norm = max(float(np.sqrt(np.mean(err * err))), 1e-10) if np.all(np.isfinite(err)) else np.inf
        return y_new, err_norm, (tab.H @ K if tab.H is not None else None)

    def dense(self, t: float) -> np.ndarray:
        """The solution on the last step [t_old, t]: the method's continuous extension (RODAS4,
        order 3, from the stages) or else the cubic Hermite interpolant of (y, f) at its ends."""
        h = self.t - self.t_old
        s = (t - self.t_old) / h
        if self.tab.H is not None:
            inner = self._hk[-1]
            for row in self._hk[-2::-1]:
                inner = row + s * inner
            return (1.0 - s) * self.y_old + s * (self.y + (1.0 - s) * inner)
        h00 = (1 + 2 * s) * (1 - s) ** 2
        h10 = s * (1 - s) ** 2
        h01 = s * s * (3 - 2 * s)
        h11 = s * s * (s - 1)
        return h00 * self.y_old + h10 * h * self.f_old + h01 * self.y + h11 * h * self.f


def stall_message(h: float, span: float) -> str:
    """The reason given for a stalled run (both integration paths)."""
    return (
        f"integration stalled: {STALL_STEPS} steps advanced less than {STALL_FRACTION * span:.3g} s "
        f"(step size {h:.3g} s); the closed loop became too stiff or singular to integrate"
    )


#: the Rosenbrock methods of :func:`flexpin.simulate` by name (``method="radau"`` is scipy's Radau IIA)
TABLEAUS = {"rodas4": RODAS4, "rodas5p": RODAS5P, "ros4": ROS4}


def start_solver(
    system, y0, t_final: float, method: str, rtol: float, atol, max_step: float, filter_error: bool = False
):
    """The step-by-step integrator of ``system`` from t = 0 and how to read its dense output.

    Parameters
    ----------
    system : callable
        f(t, y), with ``jacobian_and_time_derivative(t, y) -> (∂f/∂y, ∂f/∂t)`` (Rosenbrock) and
        ``jacobian(t, y)`` (Radau).
    y0 : ndarray
    t_final : float
    method : str
        A key of :data:`TABLEAUS`, or "radau" (the caller has checked it).
    rtol, atol, max_step
        The tolerances and the largest step.
    filter_error : bool
        :class:`Rosenbrock`'s filtered error estimate (Radau ignores it).

    Returns
    -------
    (solver, dense_of)
        ``dense_of(solver)`` is the continuous extension of its last step, a function of t.
    """
    if method in TABLEAUS:
        solver = Rosenbrock(
            system,
            system.jacobian_and_time_derivative,
            0.0,
            y0,
            t_final,
            rtol=rtol,
            atol=atol,
            max_step=max_step,
            jac_gives_dfdt=True,
            tableau=TABLEAUS[method],
            filter_error=filter_error,
        )
        return solver, lambda s: s.dense
    from scipy.integrate import Radau  # (imported here: scipy.integrate costs 0.4 s to import)

    solver = Radau(system, 0.0, y0, t_final, rtol=rtol, atol=atol, jac=system.jacobian, max_step=max_step)
    return solver, lambda s: s.dense_output()
