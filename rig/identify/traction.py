"""The traction a log shows without a model: from steady windows, the traction coefficient
actually used against the measured slip (the points of a Figure 4 of this rig).

Eq. 16 solved for mu, with T_p = r_g T_s (eq. 17):

    mu = T_p cos(beta) / (2 R_p F_s)

T_p the input torque (the input shaft sensor T_in: the rig's estimate T_p_est, inertia
and bearing drag neglected, which in a steady window leaves the bearings' few tenths of
a N m), R_p the primary running radius at the estimated ratio r_g (eq. 11 by
plant.kinematics), F_s the secondary clamping force the rig estimates from its servo
torque (F_s_est = clamp gain x T_ms_act: the friction-free statics; after a rise of T_ms
the real force is lower by the spindles' friction, paper 5.2, and mu here lower by as
much), nu the rig's slip estimate (with the ratio estimate's error, about 0.05 %-points):
on the simulated rig the points lie 7-14 % below the true curve. Each steady segment
(rig.identify.recording.steady_mask) is cut into blocks of BLOCK_S; a block gives one
point of its means (the traction used at the slip measured: a point of this rig's curve,
wherever the load puts it). Blocks with less than MIN_TORQUE of input torque are left out
(no traction is used there, the quotient is sensor noise).
"""
from __future__ import annotations

import math

import numpy as np

from plant.kinematics import Kinematics
from rig.identify.recording import Recording, steady_mask

__all__ = ["traction_points", "BLOCK_S", "MIN_TORQUE"]

BLOCK_S = 0.25          # s per point
MIN_TORQUE = 5.0        # N m of input torque below which a block gives no point


def traction_points(rec: Recording, params, t_from: float | None = None,
                    t_to: float | None = None) -> list[dict]:
    """[{t, r_g, nu, mu, T_p, F_s, samples}] of the steady blocks of ``rec`` within
    [t_from, t_to]; ``params`` the log's plant parameters (geometry, clamp gain)."""
    kin = Kinematics(params)
    cos_b = math.cos(params.geometry.beta)
    lg = rec.logged
    keep = steady_mask(rec)
    if t_from is not None:
        keep &= rec.t >= t_from
    if t_to is not None:
        keep &= rec.t <= t_to
    n_block = max(1, int(round(BLOCK_S / rec.dt)))
    F_est = lg["F_s_est"]
    if not np.isfinite(F_est).any():             # a log without the estimate: from T_ms
        F_est = kin.clamp_gain * lg["T_ms_act"]
    out = []
    edges = np.flatnonzero(np.diff(np.concatenate(([0], keep.astype(np.int8), [0]))))
    for a, b in zip(edges[::2], edges[1::2]):
        for s in range(a, b - n_block + 1, n_block):
            sl = slice(s, s + n_block)
            r_g, nu = np.nanmean(lg["r_g"][sl]), np.nanmean(lg["nu"][sl])
            T_p, F_s = np.nanmean(lg["T_in"][sl]), np.nanmean(F_est[sl])
            if not (np.isfinite([r_g, nu, T_p, F_s]).all() and abs(T_p) >= MIN_TORQUE
                    and F_s > 0):
                continue
            try:
                R_p, _ = kin.radii_for_ratio(float(r_g))
            except (ValueError, ZeroDivisionError):
                continue
            out.append({"t": float(rec.t[s]), "r_g": float(r_g), "nu": float(nu),
                        "mu": float(T_p * cos_b / (2.0 * R_p * F_s)), "T_p": float(T_p),
                        "F_s": float(F_s), "samples": n_block})
    return out
