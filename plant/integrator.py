"""Fixed-step, linearly implicit theta method for M qdd = F(q, qd, t) (issue 2, item 9).

Why this method
---------------
The Empact model is stiff in three ways (model-reference.md, Numerics): the belt slip
(dT_s/domega_s up to ~200 N m s/rad: real eigenvalues of -1500 to -6800 1/s, and far more
near standstill), the LuGre bristles (a stiff spring sigma0 while sticking, a relaxation
rate sigma0 |v| / g(v) while sliding) and the high-frequency actuation modes (translating
sheaves on stiff thrust bearings and the clamping stiffness of the belt, kHz). The
interesting dynamics are below 200 Hz. One step must cost a few microseconds of numpy.

Each step linearises the force about the state at the start of the step and solves
(Rosenbrock/W-method of one stage, written for a second-order system)::

    (M + h theta C_t + (h theta)^2 K_t) dv = h (F_n - h theta K_t v_n)
    q+ = q_n + h (v_n + theta dv),      v+ = v_n + dv

with K_t = -dF/dq and C_t = -dF/dqd the *tangent* stiffness and damping: the constant
K (without the belt spring) and D_a of eq 23, plus the per-step tangents the model adds
through :meth:`ThetaStep.step` (belt slip damping, clamping stiffness of the variator,
LuGre friction tangents). For a linear system this is the theta method, with
amplification R(z) = (1 + (1 - theta) z) / (1 - theta z), z = h lambda:

* theta = 1/2 is the trapezoidal rule: A-stable, second order, no numerical damping;
* theta slightly above 1/2 (default 0.55) keeps |R| < 1 on the whole left half plane and
  |R(inf)| = (1 - theta)/theta = 0.82, so the >100 Hz actuation modes and the stiff slip
  and bristle modes decay instead of ringing at the Nyquist frequency, while a lightly
  damped mode of frequency omega gets a numerical damping ratio of only about
  (theta - 1/2) omega h (75.7 Hz at h = 1 ms: 0.024; 24.9 Hz: 0.008).
* With an inexact tangent W the stiff limit is q+ = (1 - K/(theta K_W)) q: stable as long
  as the tangent is not underestimated by more than 1 - 1/(2 theta) (9 % at theta =
  0.55). That is why the model passes the exact tangents, not a frozen linearisation.

The step is exact for forces held constant over the step (actuator torques are passed
as their exact mean over the step) and stable for h = 0.25 ... 2 ms with no sub-steps.

Cost per step: one (24 x 36) matrix-vector product (the step is affine in state and
force once the matrix is factorised); a new factorisation (LAPACK inverse and two small
products, :func:`factor_into`, compiled: the plant's step calls it from its own compiled
code) only when the caller's tangents have moved (:meth:`factor`).
"""
from __future__ import annotations

import numpy as np

from plant.jit import njit

__all__ = ["ThetaStep", "DEFAULT_THETA", "factor_into"]

DEFAULT_THETA = 0.55


class ThetaStep:
    """One fixed step of the linearly implicit theta method for an n-DOF mechanical system.

    M, D, K   constant mass, damping and stiffness matrices (n x n) [SI]
    h         step [s];  theta in [0.5, 1]
    entries   (i, j) positions of the matrix that per-step tangent terms may touch
    out_rows  optional (m x n) rows W: each step also returns W vbar, with
              vbar = (q+ - q)/h the mean velocity over the step, and W v+ (for the
              caller's friction elements: their sliding velocities)

    The state y = [q; v] lives here (:meth:`set_state`, :attr:`y`). The per-step values
    passed to :meth:`factor` are in units of the scaled matrix
    A/h = M/h + theta C + h theta^2 K: a damping tangent c contributes ``wd * c``, a
    stiffness tangent k contributes ``wk * k`` and its force correction is
    ``- wkv * (k @ v_n)`` (both supplied by the caller, who knows the sparsity).

    With the factorisation, the step is affine in (y, f): y+ = P y + Q f with
    P = Phi - Gam (A/h)^-1 B and Q = Gam (A/h)^-1 (Phi, Gam: q+ = q + h v + h theta dv,
    v+ = v + dv; B y: the linear force), formed once per factorisation, so a step is a
    single matrix-vector product (with the W rows appended: (2n + 2m) x 3n).
    """

    def __init__(self, M, D, K, h: float, theta: float = DEFAULT_THETA, entries=(),
                 out_rows=None):
        M, D, K = (np.asarray(X, dtype=float) for X in (M, D, K))
        n = M.shape[0]
        if not (0.5 <= theta <= 1.0):
            raise ValueError(f"theta must be in [0.5, 1], got {theta}")
        if not (h > 0.0):
            raise ValueError(f"step h must be > 0, got {h}")
        self.n, self.h, self.theta = n, float(h), float(theta)
        self._n2 = 2 * n
        self.K, self.D = K, D
        self.wd = theta                  # weight of a damping tangent [A/h units]
        self.wk = h * theta * theta      # weight of a stiffness tangent
        self.wkv = h * theta             # weight of K_t v_n in the force
        self._A0 = M / h + theta * D + h * theta * theta * K
        self._ei = np.array([(i, j) for i, j in entries], dtype=np.int64).reshape(-1, 2)
        if len({(i, j) for i, j in entries}) != len(self._ei):
            raise ValueError("entries must be unique")
        # rhs = f - B @ y with y = [q; v]: the linear force -K q - (D + h theta K) v
        self._B = np.hstack([K, D + h * theta * K])
        W = np.zeros((0, n)) if out_rows is None else np.asarray(out_rows, dtype=float)
        m = W.shape[0]
        I, Z, Zm = np.eye(n), np.zeros((n, n)), np.zeros((m, n))
        # out = Phi y + Gam dv = [q+, v+, W vbar, W v+], vbar = v + theta dv
        self._Phi = np.vstack([np.hstack([I, h * I]), np.hstack([Z, I]),
                               np.hstack([Zm, W]), np.hstack([Zm, W])])
        self._Gam = np.vstack([h * theta * I, I, theta * W, W])
        self.n_out = m
        self._PQ = np.zeros((2 * n + 2 * m, 3 * n))
        self._buf = np.zeros(3 * n)                        # [y; f]
        self._out = np.zeros(2 * n + 2 * m)
        self.n_factor = 0

    # -- state ------------------------------------------------------------------------
    def set_state(self, y) -> None:
        """Set y = [q; v] [SI]."""
        self._buf[: 2 * self.n] = y

    @property
    def y(self) -> np.ndarray:
        """A copy of the state [q; v] [SI]."""
        return self._buf[: 2 * self.n].copy()

    def linear_force(self, y) -> np.ndarray:
        """-K q - D v at y = [q; v] (for diagnostics and tests) [SI]."""
        n = self.n
        return -(self.K @ y[:n]) - self.D @ y[n:]

    def compliance(self, u, v) -> float:
        """v^T A0^{-1} u with A0 = M/h + theta D + h theta^2 K (no tangents): how much a
        rank-one term u v^T of the scaled matrix changes a step; a change d of its
        coefficient matters when d * compliance is not small (Sherman-Morrison)."""
        return float(np.asarray(v, dtype=float) @ np.linalg.solve(self._A0, np.asarray(u, dtype=float)))

    # -- steps ------------------------------------------------------------------------
    def factor(self, vals=None) -> None:
        """Factorise A/h = A0/h + (vals at entries) and form P, Q; kept until the next call."""
        v = np.zeros(len(self._ei)) if vals is None else np.asarray(vals, dtype=float)
        try:
            factor_into(self._A0, self._ei, v, self._Gam, self._Phi, self._B, self._PQ)
        except np.linalg.LinAlgError as e:
            raise FloatingPointError(f"implicit step matrix is singular ({e})") from None
        self.n_factor += 1

    def solve(self, f) -> list:
        """Advance the state by h with the last factorisation; returns
        [q+, v+, W vbar, W v+] as floats.

        f  the rest of the generalised force at the start of the step (n floats):
           everything except -K q - D v, with any stiffness-tangent correction
           - wkv K_t v already included.
        """
        buf = self._buf
        n2 = self._n2
        buf[n2:] = f
        out = self._out = self._PQ.dot(buf)       # (dot: less call overhead than @)
        buf[:n2] = out[:n2]
        return out.tolist()

    def correct(self, r) -> list:
        """A Newton correction of the last step: dv += (A/h)^-1 r, q+ += h theta (that);
        r is the residual of the theta step in the units of f [SI]. Returns the new
        [q+, v+, W vbar, W v+]."""
        n2 = 2 * self.n
        out = self._out = self._out + self._PQ[:, n2:] @ np.asarray(r, dtype=float)
        self._buf[:n2] = out[:n2]
        return out.tolist()

    def step(self, y, f, vals=None):
        """set_state(y), factor(vals), solve(f): one step with fresh tangents.
        Returns (y+ as an array, the list of solve)."""
        self.set_state(y)
        self.factor(vals)
        out = self.solve(f)
        return self.y, out


@njit
def factor_into(A0, ei, vals, Gam, Phi, B, PQ):
    """PQ = [Phi - Q B, Q] with Q = Gam (A0 + vals at the entries ei)^-1: the affine step
    map of :class:`ThetaStep` for a new tangent (module docstring)."""
    A = A0.copy()
    for k in range(ei.shape[0]):
        A[ei[k, 0], ei[k, 1]] += vals[k]
    Q = np.dot(Gam, np.linalg.inv(A))
    n2 = B.shape[1]
    PQ[:, :n2] = Phi - np.dot(Q, B)
    PQ[:, n2:] = Q
