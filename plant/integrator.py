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

Cost per step: one rhs matvec, one 12x12 triangular solve with a kept LU factorisation
(LAPACK dgetrs, ~1 us), one output matvec; a new factorisation (dgetrf, ~3 us) only when
the caller's tangents have moved (:meth:`factor`); everything else the caller does with
floats.
"""
from __future__ import annotations

import numpy as np
from scipy.linalg import lapack

__all__ = ["ThetaStep", "DEFAULT_THETA"]

DEFAULT_THETA = 0.55


class ThetaStep:
    """One fixed step of the linearly implicit theta method for an n-DOF mechanical system.

    M, D, K   constant mass, damping and stiffness matrices (n x n) [SI]
    h         step [s];  theta in [0.5, 1]
    entries   (i, j) positions of the matrix that per-step tangent terms may touch
    out_rows  extra linear outputs: a matrix (m x n) W; :meth:`step` then also returns
              W @ vbar, with vbar = (q+ - q_n)/h the mean velocity over the step, and
              W @ v+ (e.g. the relative velocities of friction elements).

    The per-step values passed to :meth:`step` are in units of the scaled matrix
    A/h = M/h + theta C + h theta^2 K: a damping tangent c contributes ``wd * c``, a
    stiffness tangent k contributes ``wk * k`` and its force correction is
    ``- wkv * (k @ v_n)`` (both supplied by the caller, who knows the sparsity).
    """

    def __init__(self, M, D, K, h: float, theta: float = DEFAULT_THETA, entries=(), out_rows=None):
        M, D, K = (np.asarray(X, dtype=float) for X in (M, D, K))
        n = M.shape[0]
        if not (0.5 <= theta <= 1.0):
            raise ValueError(f"theta must be in [0.5, 1], got {theta}")
        if not (h > 0.0):
            raise ValueError(f"step h must be > 0, got {h}")
        self.n, self.h, self.theta = n, float(h), float(theta)
        self.K, self.D = K, D
        self.wd = theta                  # weight of a damping tangent [A/h units]
        self.wk = h * theta * theta      # weight of a stiffness tangent
        self.wkv = h * theta             # weight of K_t v_n in the force
        A0 = M / h + theta * D + h * theta * theta * K
        # A is assembled transposed in C order, so that A0t.reshape(n, n).T is A in
        # Fortran order and dgesv takes it without a copy.
        self._A0t = np.ascontiguousarray(A0.T).ravel()
        self._A = self._A0t.copy()
        self._idx = np.array([j * n + i for i, j in entries], dtype=np.intp)
        if len(set(self._idx.tolist())) != len(self._idx):
            raise ValueError("entries must be unique")
        self._Af = self._A.reshape(n, n).T
        # rhs = f - B @ y with y = [q; v]: the linear force -K q - (D + h theta K) v
        self._B = np.hstack([K, D + h * theta * K])
        W = np.zeros((0, n)) if out_rows is None else np.asarray(out_rows, dtype=float)
        m = W.shape[0]
        # out = Phi @ y + Gam @ dv = [q+, v+, W vbar, W v+]
        I, Z = np.eye(n), np.zeros((n, n))
        self._Phi = np.vstack([np.hstack([I, h * I]), np.hstack([Z, I]),
                               np.hstack([np.zeros((m, n)), W]), np.hstack([np.zeros((m, n)), W])])
        self._Gam = np.vstack([h * theta * I, I, theta * W, W])
        self.n_out = m
        self.n_factor = 0
        self._lu = self._piv = None

    def linear_force(self, y) -> np.ndarray:
        """-K q - D v at y = [q; v] (for diagnostics and tests) [SI]."""
        n = self.n
        return -(self.K @ y[:n]) - self.D @ y[n:]

    def compliance(self, u, v) -> float:
        """v^T A0^{-1} u with A0 = M/h + theta D + h theta^2 K (no tangents): how much a
        rank-one term u v^T of the scaled matrix changes a step; a change d of its
        coefficient matters when d * compliance is not small (Sherman-Morrison)."""
        A0 = self._A0t.reshape(self.n, self.n).T
        return float(np.asarray(v, dtype=float) @ np.linalg.solve(A0, np.asarray(u, dtype=float)))

    def factor(self, vals=None) -> None:
        """LU-factorise A/h = A0/h + (vals at entries); kept until the next call."""
        A = self._A
        A[:] = self._A0t
        if vals is not None and len(self._idx):
            A[self._idx] += vals
        lu, piv, info = lapack.dgetrf(self._Af, overwrite_a=1)
        if info != 0:
            raise FloatingPointError(f"implicit step matrix is singular (dgetrf info {info})")
        self._lu, self._piv = lu, piv
        self.n_factor += 1

    def solve(self, y: np.ndarray, f):
        """Advance y = [q; v] by h with the last factorisation.

        f  the rest of the generalised force at the start of the step (n floats):
           everything except -K q - D v, with any stiffness-tangent correction
           - wkv K_t v already included.
        Returns (y+, out) with out = [q+, v+, W vbar, W v+] as a list of floats.
        """
        rhs = np.asarray(f, dtype=float) - self._B @ y
        dv, info = lapack.dgetrs(self._lu, self._piv, rhs, overwrite_b=1)
        out = self._Phi @ y + self._Gam @ dv
        if self.n_out:
            return out[: 2 * self.n], out.tolist()
        return out, out.tolist()

    def correct(self, y: np.ndarray, r):
        """A Newton correction of the last step: dv += (A/h)^-1 r, q+ += h theta (that);
        r is the residual of the theta step in the units of f [SI]. Returns (y+, out)."""
        d, info = lapack.dgetrs(self._lu, self._piv, np.asarray(r, dtype=float), overwrite_b=1)
        out = y + self._Gam[: 2 * self.n] @ d
        if self.n_out:
            raise NotImplementedError("correct() with out_rows")
        return out, out.tolist()

    def step(self, y: np.ndarray, f, vals=None):
        """factor(vals) then solve(y, f): one step with fresh tangents."""
        self.factor(vals)
        return self.solve(y, f)
