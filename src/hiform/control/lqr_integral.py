r"""LQR with integral action, LQR-I (Eqs. 28-31, Appendix B of the paper).

The law of one drone (Eq. 31), with the five interpretation choices of docs/paper-notes.md
(LQR-I) that reproduce the paper's Tables 4-7:

.. math::

    u = K_i \xi - K_p (x - x_0), \qquad \dot\xi = r_f - p, \qquad
    r_f = [r_x,\ r_y,\ G_{z_r} r_z]

where :math:`p = [X, Y, Z]` is the drone's position, :math:`x_0` its initial state (only its
position is non-zero), :math:`\xi` the integral of the position error, and the prefilter
:math:`G_{z_r}(s) = 1/(0.57 s + 1)` acts on the root's z reference only (followers take their
leader's position unfiltered). There is no hover trim: the z integrator builds up
:math:`m g` by itself, so every drone first sinks a little. The gains come from python-control's
:func:`control.lqr` on the linear model of Eq. 15 augmented with the integrals of the position
(``integral_action``), with Q's 15 entries read as [x in Eq. 7 order, integrals] and R = I.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from hiform._jit import njit
from hiform.control.base import Controller
from hiform.control.filters import prefilter
from hiform.dynamics import N_INPUTS, N_STATES, X, Y, Z, linearize
from hiform.errors import ConfigError, shown
from hiform.params import QuadParams, PAPER_PARAMS

__all__ = ["APPENDIX_B_Q_DIAG", "APPENDIX_B_R_DIAG", "PREFILTER_TAU_S", "LqrGains",
           "design_lqr_integral", "design_lqr_integral_discrete", "discrete_loop_matrices",
           "LqrIntegral", "lqr_integral_law"]

# Appendix B, read as in docs/paper-notes.md (LQR-I, first choice): [x in Eq. 7 order (12),
# integrals of e_x, e_y, e_z (3)].
APPENDIX_B_Q_DIAG = np.array(
    [3.0, 4.5, 6000.0, 1080.0, 1080.0, 1080.0, 180.0, 180.0, 180.0, 0.5, 0.75, 1000.0,
     15.0, 22.5, 30000.0]
)
APPENDIX_B_R_DIAG = np.ones(4)
PREFILTER_TAU_S = 0.57  # G_zr = 1/(0.57 s + 1), Appendix B

# Layout of the parameter row: Kp (4x12, row-major), Ki (4x3, row-major), prefilter on/off, its
# (A, B, C, D); each block starts where the previous one ends.
_N_INT = 3  # integrated outputs: X, Y, Z
_KP = 0
_KI = _KP + N_INPUTS * N_STATES
_PF_ON = _KI + N_INPUTS * _N_INT
_PF = _PF_ON + 1
N_PARAMS = _PF + 4


def _listed(values: np.ndarray) -> str:
    """A vector for a one-line error message (``[-3, 4.5, ...]``, cut short)."""
    return shown([float(v) for v in np.ravel(values)], 120)


@dataclass(frozen=True)
class LqrGains:
    """Gains of the LQR-I law: ``u = Ki xi - Kp (x - x0)``.

    Attributes
    ----------
    Kp : ndarray, shape (4, 12)
        State feedback gain.
    Ki : ndarray, shape (4, 3)
        Integral gain on the integrals of ``e = r - p``.
    poles : ndarray, shape (15,)
        Closed-loop poles of the augmented linear design model [1/s].
    """

    Kp: np.ndarray
    Ki: np.ndarray
    poles: np.ndarray


def design_lqr_integral(A: np.ndarray, B: np.ndarray, C_int: np.ndarray, Q: np.ndarray,
                        R: np.ndarray) -> LqrGains:
    r"""LQR gains with integral action on ``C_int x`` (python-control's ``lqr(integral_action=)``).

    Minimises :math:`J = \int_0^\infty (x_a^T Q x_a + u^T R u)\,dt` for the augmented state
    :math:`x_a = [x;\ z]`, :math:`\dot z = C_{int} x`. python-control returns
    :math:`u = -K x_a = -K_p x - K_z z`; with :math:`\xi = \int (r - C_{int} x)` this is
    :math:`u = K_i \xi - K_p x` with :math:`K_i = K_z` (Eq. 31). Eq. 28 weights the derivative
    of :math:`x_a`, which is not a standard LQR cost; the standard cost on :math:`x_a` is used
    (docs/paper-notes.md).

    Parameters
    ----------
    A : ndarray, shape (n, n)
    B : ndarray, shape (n, m)
    C_int : ndarray, shape (k, n)
        Outputs to integrate.
    Q : ndarray, shape (n + k, n + k)
    R : ndarray, shape (m, m)

    Returns
    -------
    LqrGains
    """
    import control

    n = A.shape[0]
    k = C_int.shape[0]
    if Q.shape != (n + k, n + k):
        raise ConfigError(f"Q must be {(n + k, n + k)} for the augmented system, got {Q.shape}")
    sys = control.ss(A, B, np.eye(n), np.zeros((n, B.shape[1])))
    K, _, poles = control.lqr(sys, Q, R, integral_action=C_int)
    K = np.asarray(K)
    return LqrGains(Kp=K[:, :n].copy(), Ki=K[:, n:].copy(), poles=np.asarray(poles))


def design_lqr_integral_discrete(A: np.ndarray, B: np.ndarray, C_int: np.ndarray, Q: np.ndarray,
                                 R: np.ndarray, period_s: float) -> LqrGains:
    r"""Discrete-time LQR gains with integral action, for the law sampled every ``period_s``.

    The plant is discretised with a zero-order hold (:func:`scipy.signal.cont2discrete`),
    :math:`x_{k+1} = A_d x_k + B_d u_k`, and the integrator is the law's memory advanced by its
    own zero-order hold, :math:`z_{k+1} = z_k + h\,C_{int} x_k` (what a sampled controller can
    compute from its samples); :func:`control.dlqr` minimises
    :math:`\sum_k x_{a,k}^T (Q h) x_{a,k} + u_k^T (R h) u_k` (the continuous cost's weights per
    unit time). ``poles`` are the closed loop's eigenvalues in the z-plane, exactly those of the
    implemented loop on the linear model. Gains as in :func:`design_lqr_integral`.
    """
    import control
    from scipy.signal import cont2discrete

    n, m = B.shape
    k = C_int.shape[0]
    if Q.shape != (n + k, n + k):
        raise ConfigError(f"Q must be {(n + k, n + k)} for the augmented system, got {Q.shape}")
    h = float(period_s)
    Ad, Bd, *_ = cont2discrete((A, B, np.eye(n), np.zeros((n, m))), h, method="zoh")
    Phi = np.block([[Ad, np.zeros((n, k))], [h * C_int, np.eye(k)]])
    Gam = np.vstack([Bd, np.zeros((k, m))])
    K, _, poles = control.dlqr(Phi, Gam, Q * h, R * h)
    K = np.asarray(K)
    return LqrGains(Kp=K[:, :n].copy(), Ki=K[:, n:].copy(), poles=np.asarray(poles))


def discrete_loop_matrices(A: np.ndarray, B: np.ndarray, C_int: np.ndarray, gains: LqrGains,
                           period_s: float) -> np.ndarray:
    r"""The sampled closed loop's matrix :math:`\Phi - \Gamma K` on the augmented state
    :math:`[x; z]` (the model of :func:`design_lqr_integral_discrete`), whatever the gains'
    design: its eigenvalues say whether a set of gains held at ``period_s`` is stable."""
    from scipy.signal import cont2discrete

    n, m = B.shape
    k = C_int.shape[0]
    h = float(period_s)
    Ad, Bd, *_ = cont2discrete((A, B, np.eye(n), np.zeros((n, m))), h, method="zoh")
    Phi = np.block([[Ad, np.zeros((n, k))], [h * C_int, np.eye(k)]])
    Gam = np.vstack([Bd, np.zeros((k, m))])
    return Phi - Gam @ np.hstack([gains.Kp, gains.Ki])


def _design_cached(A, B, C_int, Q, R) -> LqrGains:
    """:func:`design_lqr_integral`, remembered on disk for processes that have not imported
    python-control (see :mod:`hiform._cache`)."""
    from hiform._cache import memo_arrays

    def compute():
        g = design_lqr_integral(A, B, C_int, Q, R)
        return {"Kp": g.Kp, "Ki": g.Ki, "poles": g.poles}

    out = memo_arrays("lqr-integral", (A, B, C_int, Q, R), compute, library="control")
    return LqrGains(Kp=out["Kp"], Ki=out["Ki"], poles=out["poles"])


def _design_discrete_cached(A, B, C_int, Q, R, period_s) -> LqrGains:
    """:func:`design_lqr_integral_discrete`, remembered on disk like :func:`_design_cached`."""
    from hiform._cache import memo_arrays

    def compute():
        g = design_lqr_integral_discrete(A, B, C_int, Q, R, period_s)
        return {"Kp": g.Kp, "Ki": g.Ki, "poles": g.poles}

    out = memo_arrays("lqr-integral-discrete", (A, B, C_int, Q, R, np.array([period_s])), compute,
                      library="control")
    return LqrGains(Kp=out["Kp"], Ki=out["Ki"], poles=out["poles"])


@njit(inline="always")
def lqr_integral_law(t, x, c, sp, spdot, x0, cp, u, cdot, aux):
    """LQR-I law of one drone (see the module docstring); ``c = [xi_x, xi_y, xi_z, q_prefilter]``.

    ``aux[0]`` receives the z reference the integrator sees (after the prefilter on the root).
    """
    pf_on = cp[_PF_ON] > 0.5
    pfa, pfb, pfc, pfd = cp[_PF], cp[_PF + 1], cp[_PF + 2], cp[_PF + 3]
    rz = sp[2]
    if pf_on:
        rz = pfc * c[3] + pfd * sp[2]
        cdot[3] = pfa * c[3] + pfb * sp[2]
    else:
        cdot[3] = 0.0
    cdot[0] = sp[0] - x[X]
    cdot[1] = sp[1] - x[Y]
    cdot[2] = rz - x[Z]
    aux[0] = rz
    # The four inputs accumulate side by side (independent chains; the same order of terms
    # within each input as a row-by-row loop).
    a0 = a1 = a2 = a3 = 0.0
    for k in range(_N_INT):
        v = c[k]
        a0 += cp[_KI + k] * v
        a1 += cp[_KI + _N_INT + k] * v
        a2 += cp[_KI + 2 * _N_INT + k] * v
        a3 += cp[_KI + 3 * _N_INT + k] * v
    for k in range(N_STATES):
        v = x[k] if k < X else x[k] - x0[k - X]  # deviation from the initial position
        a0 -= cp[_KP + k] * v
        a1 -= cp[_KP + N_STATES + k] * v
        a2 -= cp[_KP + 2 * N_STATES + k] * v
        a3 -= cp[_KP + 3 * N_STATES + k] * v
    u[0] = a0
    u[1] = a1
    u[2] = a2
    u[3] = a3


@dataclass(frozen=True, eq=False)
class LqrIntegral(Controller):
    """The LQR-I controller: designed once on the nominal model, shared by all drones.

    The design (gains and the prefilter's state space) happens at construction;
    :meth:`parameters` only lays the numbers out per drone.

    Parameters
    ----------
    q_diag : array_like, shape (15,)
        Diagonal of Q, [x in Eq. 7 order, integrals of e_x, e_y, e_z] (Appendix B).
    r_diag : array_like, shape (4,)
        Diagonal of R (Appendix B: ones).
    prefilter_tau_s : float or None
        Time constant of the root's z prefilter [s]; None switches it off.
    sample_period_s : float or None
        None: the paper's continuous design (:func:`control.lqr`). A period [s]: the discrete
        design for the law sampled at that period (:func:`design_lqr_integral_discrete`,
        :func:`control.dlqr`); :meth:`sampled` makes it, and :func:`hiform.simulate` uses it
        when given a control rate.
    model : QuadParams
        Design model (the nominal drone; robustness cases change the plant only).

    Examples
    --------
    >>> ctrl = LqrIntegral()
    >>> g = ctrl.gains
    >>> g.Kp.shape, g.Ki.shape, bool(np.all(g.poles.real < 0))
    ((4, 12), (4, 3), True)
    """

    q_diag: np.ndarray = field(default_factory=lambda: APPENDIX_B_Q_DIAG.copy())
    r_diag: np.ndarray = field(default_factory=lambda: APPENDIX_B_R_DIAG.copy())
    prefilter_tau_s: float | None = PREFILTER_TAU_S
    sample_period_s: float | None = None
    model: QuadParams = PAPER_PARAMS
    name: str = "lqr-i"
    n_ctrl_states: int = 4
    aux_names: tuple[str, ...] = ("r_z",)

    def __post_init__(self):
        q = np.asarray(self.q_diag, dtype=float)
        r = np.asarray(self.r_diag, dtype=float)
        if q.shape != (15,) or np.any(q < 0) or not np.all(np.isfinite(q)):
            raise ConfigError(f"LQR-I q_diag must be 15 finite non-negative numbers, got {_listed(q)}")
        if r.shape != (4,) or np.any(r <= 0) or not np.all(np.isfinite(r)):
            raise ConfigError(f"LQR-I r_diag must be 4 finite positive numbers, got {_listed(r)}")
        tau = self.prefilter_tau_s
        if tau is not None and (isinstance(tau, bool) or not isinstance(tau, (int, float, np.integer, np.floating))
                                or not (np.isfinite(tau) and tau > 0)):
            raise ConfigError(f"LQR-I prefilter_tau_s must be a positive number of seconds or None, got {shown(tau)}")
        object.__setattr__(self, "q_diag", q)
        object.__setattr__(self, "r_diag", r)
        A, B = linearize(self.model)
        C = np.zeros((_N_INT, N_STATES))
        C[0, X], C[1, Y], C[2, Z] = 1.0, 1.0, 1.0
        h = self.sample_period_s
        if h is not None and not (isinstance(h, (int, float)) and np.isfinite(h) and h > 0):
            raise ConfigError(f"LQR-I sample_period_s must be a positive number of seconds or None, got {h!r}")
        try:  # numpy's overflow warnings of a failing design are left out: it fails in one line
            with np.errstate(all="ignore"):
                gains = (_design_cached(A, B, C, np.diag(q), np.diag(r)) if h is None
                         else _design_discrete_cached(A, B, C, np.diag(q), np.diag(r), float(h)))
        except (ValueError, ArithmeticError, np.linalg.LinAlgError) as exc:  # e.g. R numerically singular
            if isinstance(exc, ConfigError):
                raise
            how = "" if h is None else f" sampled every {float(h):g} s"
            raise ConfigError(f"LQR-I{how} cannot be designed with q_diag = {_listed(q)}, r_diag = {_listed(r)}: "
                              f"{' '.join(str(exc).split())}") from None
        if not (np.all(np.isfinite(gains.Kp)) and np.all(np.isfinite(gains.Ki))):
            raise ConfigError(f"LQR-I with q_diag = {_listed(q)}, r_diag = {_listed(r)} gives non-finite gains")
        object.__setattr__(self, "_gains", gains)
        object.__setattr__(self, "_prefilter", None if self.prefilter_tau_s is None
                           else prefilter(self.prefilter_tau_s))

    law = staticmethod(lqr_integral_law)

    @property
    def gains(self) -> LqrGains:
        """The designed gains (computed once, at construction); ``poles`` in the s-plane for the
        continuous design, in the z-plane for a discrete one."""
        return self._gains  # type: ignore[attr-defined]

    def sampled(self, period_s: float) -> "LqrIntegral":
        """This controller designed for the law sampled every ``period_s`` (``control.dlqr``).

        Examples
        --------
        >>> g = LqrIntegral().sampled(0.01).gains
        >>> bool(np.all(np.abs(g.poles) < 1))  # stable in the z-plane
        True
        """
        from dataclasses import replace

        return replace(self, sample_period_s=float(period_s))

    def memory_matrix(self, cp_row: np.ndarray) -> np.ndarray:
        """The memory's own Jacobian (4, 4): the integrators' inputs do not depend on the memory
        but through the root's prefilter (``xi_z' = C q + D r_z - z``, ``q' = A q + B r_z``)."""
        row = np.asarray(cp_row, dtype=float)
        M = np.zeros((4, 4))
        if row[_PF_ON] > 0.5:
            M[2, 3] = row[_PF + 2]
            M[3, 3] = row[_PF]
        return M

    def closed_loop_poles(self, period_s: float | None = None) -> np.ndarray:
        """Eigenvalues of the linear closed loop with these gains: in the s-plane (continuous
        loop) when ``period_s`` is None, else in the z-plane with the law sampled every
        ``period_s`` (whatever the gains' design: the paper's continuous gains held at 100 Hz
        have poles outside the unit circle)."""
        A, B = linearize(self.model)
        C = np.zeros((_N_INT, N_STATES))
        C[0, X], C[1, Y], C[2, Z] = 1.0, 1.0, 1.0
        g = self.gains
        if period_s is None:
            Aa = np.block([[A - B @ g.Kp, -B @ g.Ki], [C, np.zeros((_N_INT, _N_INT))]])
            return np.linalg.eigvals(Aa)
        return np.linalg.eigvals(discrete_loop_matrices(A, B, C, g, period_s))

    def parameters(self, formation, model=None):
        g = self.gains
        row = np.zeros(N_PARAMS)
        row[_KP:_KI] = g.Kp.reshape(-1)
        row[_KI:_PF_ON] = g.Ki.reshape(-1)
        rows = np.tile(row, (formation.n_drones, 1))
        if self.prefilter_tau_s is not None:
            rows[formation.leader < 0, _PF_ON] = 1.0
            rows[:, _PF:_PF + 4] = self._prefilter  # type: ignore[attr-defined]
        return rows

    def initial_state(self, formation, model=None):
        """Integrators at zero; the root's prefilter starts at its initial altitude (z = 0 in the paper)."""
        c0 = np.zeros((formation.n_drones, self.n_ctrl_states))
        if self.prefilter_tau_s is not None:
            _, _, pfc, _ = self._prefilter  # type: ignore[attr-defined]
            roots = formation.leader < 0
            c0[roots, 3] = np.asarray(formation.initial_position_m)[roots, 2] / pfc
        return c0

    def settings(self):
        return {"name": self.name, "q_diag": self.q_diag.tolist(), "r_diag": self.r_diag.tolist(),
                "prefilter_tau_s": self.prefilter_tau_s,
                "design": "lqr" if self.sample_period_s is None else "dlqr",
                "sample_period_s": self.sample_period_s}
