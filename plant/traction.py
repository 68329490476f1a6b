"""Traction coefficient mu(nu, r_g), belt slip and belt torque (paper eqs 16-18, Figure 4).

Why: the belt torque couples the primary and secondary shafts; its slope in slip is the
belt damping c_br of eq 19 (the root locus of Figure 5) and the stiffness A3's integrator
must treat implicitly. Parameters: the ``traction:`` section of configs/plant/empact.yaml.
"""
from __future__ import annotations

import math
from dataclasses import dataclass

from plant.config import Section
from plant.params import param

__all__ = ["TractionCurve", "TractionParams"]


@dataclass(frozen=True)
class TractionCurve:
    """One measured traction curve of Figure 4, fitted analytically (see :func:`mu`).

    r_g       ratio of the measurement [-]
    mu_max    maximum traction coefficient [-]
    nu_max    slip at the maximum [-]
    k_micro   slope at nu = 0 in units of mu_max/nu_max [-], 1 < k_micro <= 3
    mu_inf    macro-slip asymptote [-] (= mu_max: flat; < mu_max: falling, unstable)
    nu_w      width of the macro-slip decay [-]
    """
    name: str
    r_g: float
    mu_max: float
    nu_max: float
    k_micro: float
    mu_inf: float
    nu_w: float

    @classmethod
    def from_section(cls, name: str, sec: Section) -> "TractionCurve":
        c = cls(name=name,
                r_g=param(sec, "r_g", "1", min=0.1, max=10.0),
                mu_max=param(sec, "mu_max", "1", positive=True, max=1.0),
                nu_max=param(sec, "nu_max", "1", positive=True, max=0.5),
                k_micro=param(sec, "k_micro", "1", min=1.0, max=3.0),
                mu_inf=param(sec, "mu_inf", "1", min=0.0, max=1.0),
                nu_w=param(sec, "nu_w", "1", positive=True, max=1.0))
        if c.mu_inf > c.mu_max:
            raise sec.error("mu_inf", f"must be <= mu_max = {c.mu_max:g} (the maximum is the "
                                      f"maximum), got {c.mu_inf:g}")
        sec.done()
        return c


@dataclass(frozen=True)
class TractionParams:
    """Traction curves ordered by r_g, and the slip regularisation speed omega_eps [rad/s]."""
    curves: tuple
    omega_eps: float

    @classmethod
    def from_section(cls, sec: Section) -> "TractionParams":
        omega_eps = param(sec, "omega_eps", "rad/s", positive=True, max=100.0)
        curves = tuple(TractionCurve.from_section(n, s) for n, s in sec.sections("curves"))
        if not curves:
            raise sec.error("curves", "needs at least one traction curve")
        for c0, c1 in zip(curves, curves[1:]):
            if not c1.r_g > c0.r_g:
                raise sec.error("curves", f"curves must be listed by increasing r_g: "
                                          f"{c1.name} (r_g {c1.r_g:g}) after {c0.name} "
                                          f"(r_g {c0.r_g:g})")
        sec.done()
        return cls(curves=curves, omega_eps=omega_eps)
