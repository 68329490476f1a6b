"""LuGre friction elements of the actuation and driveline (paper section 5.1; Canudas de
Wit et al. 1995; Olsson et al. 1998), with a bristle update that is stable at h = 1 ms.

Why: the paper's friction in the worm gear, spindles, bearings and gears is what makes
the secondary clamping force settle near 18 kN instead of 20 kN after the T_ms step and
holds the primary servo torque near 0 when not shifting (section 5.2); LuGre gives that
hysteresis and stiction continuously. Parameters: the ``friction:`` section of
configs/plant/empact.yaml.

Model (Canudas de Wit et al. 1995, eqs 1-4), per element, v the sliding velocity:
    dz/dt = v - sigma0 |v| z / g(v),   g(v) = Fc' + (Fs' - Fc') exp(-(v/vs)^2),
    F = sigma0 z + sigma1 dz/dt + sigma2 v,
with levels that may grow with a load N (screw and worm friction is roughly
proportional to the force they carry): Fc' = Fc + load_c |N|, Fs' = Fs + load_s |N|.

Discrete update (reference Numerics): for v held over the step h the bristle equation
is linear in z with rate lambda = sigma0 |v| / g(v), so
    z+ = z e^{-lambda h} + v h (1 - e^{-lambda h}) / (lambda h)
       = z_ss + (z - z_ss) e^{-lambda h},   z_ss = sgn(v) g(v) / sigma0,
exact and unconditionally stable (explicit Euler needs lambda h < 2, i.e. h < 2 g/(sigma0 |v|):
20 us at sigma0 = 1e5 N/m, Fc = 1 N, v = 1 m/s). The force returned is the mean over the
step (its impulse / h: the mean bristle deflection and the mean bristle rate (z+ - z)/h,
both exact for v held), which is what a momentum update m (v+ - v) = h (f - F) needs and
keeps the sliding minimum right at h = 1 ms. It is a smooth function of v over the
step; its slope dF/dv (the effective viscous coefficient, sigma0 h/2 + sigma1 + sigma2
when sticking) lets an integrator treat the element implicitly: solve
m (v+ - v)/h = f - F(v+) with one or two Newton steps.
"""
from __future__ import annotations
import math
from dataclasses import dataclass

from plant.config import Section
from plant.jit import njit
from plant.params import param

__all__ = ["LuGreParams", "FrictionParams", "LuGre", "lugre_update", "lugre_core", "lugre_constants",
           "steady_force"]

# kind -> (coordinate unit, force unit): a rotational element acts on an angle with a torque.
_UNITS = {"rotational": ("rad", "N m"), "translational": ("m", "N")}


@dataclass(frozen=True)
class LuGreParams:
    """One LuGre element, in its coordinate's units (X = m or rad, F = N or N m).

    sigma0 bristle stiffness [F/X], sigma1 bristle damping [F s/X], sigma2 viscous [F s/X],
    Fc Coulomb and Fs static (stiction) level [F], vs Stribeck velocity [X/s],
    load_c, load_s: Coulomb and static levels added per unit of the load passed to step [-].
    """
    name: str
    kind: str
    sigma0: float
    sigma1: float
    sigma2: float
    Fc: float
    Fs: float
    vs: float
    load_c: float
    load_s: float

    @classmethod
    def from_section(cls, name: str, sec: Section) -> "LuGreParams":
        kind = sec.string("kind", choices=tuple(_UNITS))
        X, F = _UNITS[kind]
        p = cls(name=name, kind=kind,
                sigma0=param(sec, "sigma0", f"{F}/{X}", positive=True),
                sigma1=param(sec, "sigma1", f"{F} s/{X}", min=0.0),
                sigma2=param(sec, "sigma2", f"{F} s/{X}", min=0.0),
                Fc=param(sec, "Fc", F, min=0.0),
                Fs=param(sec, "Fs", F, min=0.0),
                vs=param(sec, "vs", f"{X}/s", positive=True),
                load_c=param(sec, "load_c", "1", min=0.0, max=5.0),
                load_s=param(sec, "load_s", "1", min=0.0, max=5.0))
        if p.Fs < p.Fc:
            raise sec.error("Fs", f"static level must be >= Coulomb level Fc = {p.Fc:g}, got {p.Fs:g}")
        if p.load_s < p.load_c:
            raise sec.error("load_s", f"must be >= load_c = {p.load_c:g}, got {p.load_s:g}")
        sec.done()
        return p


@dataclass(frozen=True)
class FrictionParams:
    """The named friction elements (worm, spindle_p, spindle_s, bearings, gears, ...)."""
    elements: tuple

    def __getitem__(self, name: str) -> LuGreParams:
        for e in self.elements:
            if e.name == name:
                return e
        raise KeyError(f"no friction element '{name}'; known: {', '.join(self.names)}")

    @property
    def names(self) -> tuple:
        return tuple(e.name for e in self.elements)

    def make(self) -> dict:
        """{name: LuGre} with zero bristle states, one per element."""
        return {e.name: LuGre(e) for e in self.elements}

    @classmethod
    def from_section(cls, sec: Section) -> "FrictionParams":
        elements = tuple(LuGreParams.from_section(n, s) for n, s in sec.sections("elements"))
        sec.done()
        return cls(elements=elements)


def lugre_constants(p: LuGreParams, h: float) -> tuple:
    """The constants of :func:`lugre_core` for element p at step h [s] (formed once per
    element: the step loop of plant/model.py passes them instead of p)."""
    return tuple(float(x) for x in (p.sigma0, p.vs, p.vs * p.vs, p.Fc, p.Fs - p.Fc, p.load_c,
                                    p.load_s - p.load_c, h, p.sigma0 * h, p.sigma1 / h,
                                    p.sigma2))


def lugre_update(z: float, v: float, h: float, N: float, p: LuGreParams) -> tuple[float, float, float]:
    """(z+, F, dF/dv) for one step h [s] at sliding velocity v held over the step.

    z [X] bristle state at the start of the step, N the load [F] (module docstring);
    F [F] the mean friction force over the step (its impulse / h), dF/dv [F s/X] its slope
    with z fixed. With x = lambda h, z(t) = z_ss + (z - z_ss) e^{-lambda t}:
        z+    = z e^{-x} + v h (1 - e^{-x})/x
        mean z = z (1 - e^{-x})/x + v h (x - 1 + e^{-x})/x^2
        F     = sigma0 mean z + sigma1 (z+ - z)/h + sigma2 v.
    """
    return lugre_core(float(z), float(v), float(N), lugre_constants(p, h))


@njit
def lugre_core(z: float, v: float, N: float, k) -> tuple[float, float, float]:
    """:func:`lugre_update` with the element's constants k = lugre_constants(p, h) (a
    tuple, or the same 11 numbers as an array)."""
    s0, vs, vs2, Fc, dF0, lc, dl = k[0], k[1], k[2], k[3], k[4], k[5], k[6]
    h, s0h, c1, s2 = k[7], k[8], k[9], k[10]
    av = v if v >= 0.0 else -v
    ex = math.exp(-(v / vs) ** 2)
    aN = N if N >= 0.0 else -N
    dg = dF0 + dl * aN
    g = Fc + lc * aN + dg * ex
    if g < 1e-300:
        g = 1e-300
    x = s0 * av * h / g                          # lambda h
    if x < 1e-3:                                 # series: no cancellation
        E = math.exp(-x)
        ph = 1.0 - x * (0.5 - x * (1.0 / 6.0 - x / 24.0))          # (1 - e^-x)/x
        dph = -0.5 + x * (1.0 / 3.0 - x / 8.0)                     # its derivative
        qq = 0.5 - x * (1.0 / 6.0 - x * (1.0 / 24.0 - x / 120.0))  # (x - 1 + e^-x)/x^2
        dqq = -1.0 / 6.0 + x * (1.0 / 12.0 - x / 40.0)
    else:
        # 1 - e^-x, to full precision; 1.0 exactly beyond x = 40 (e^-40 < half an ulp)
        om = -math.expm1(-x) if x < 40.0 else 1.0
        E = 1.0 - om
        ph = om / x
        dph = (E * x - om) / (x * x)
        qq = (x - om) / (x * x)
        dqq = -(dph + qq) / x
    vh = v * h
    zn = z * E + vh * ph
    zm = z * ph + vh * qq
    # d(lambda h)/dv with g'(v) = -2 v dg e^{-(v/vs)^2} / vs^2
    gp = -2.0 * v * dg * ex / vs2
    dx = s0h * ((1.0 if v > 0.0 else (-1.0 if v < 0.0 else 0.0)) / g - av * gp / (g * g))
    dzn = -z * E * dx + h * ph + vh * dph * dx
    dzm = z * dph * dx + h * qq + vh * dqq * dx
    F = s0 * zm + c1 * (zn - z) + s2 * v
    return zn, F, s0 * dzm + c1 * dzn + s2


def steady_force(v: float, p: LuGreParams, N: float = 0.0) -> float:
    """Steady-state friction sgn(v) g(v) + sigma2 v [F] (the Stribeck curve)."""
    aN = abs(N)
    g = p.Fc + p.load_c * aN + ((p.Fs - p.Fc) + (p.load_s - p.load_c) * aN) * math.exp(-(v / p.vs) ** 2)
    return math.copysign(g, v) * (v != 0.0) + p.sigma2 * v


class LuGre:
    """One friction element with its bristle state z [X] (see :func:`lugre_update`)."""
    __slots__ = ("p", "z", "F", "dF_dv")

    def __init__(self, p: LuGreParams, z: float = 0.0):
        self.p, self.z, self.F, self.dF_dv = p, z, 0.0, 0.0

    @property
    def name(self) -> str:
        return self.p.name

    def peek(self, v: float, h: float, N: float = 0.0) -> tuple[float, float]:
        """(F, dF/dv) the step would give, state unchanged (for a Newton iteration)."""
        _, F, dF = lugre_update(self.z, v, h, N, self.p)
        return F, dF

    def step(self, v: float, h: float, N: float = 0.0) -> float:
        """Advance the bristle state over h [s] at velocity v; return the force [F]."""
        self.z, self.F, self.dF_dv = lugre_update(self.z, v, h, N, self.p)
        return self.F

    def reset(self, z: float = 0.0) -> None:
        self.z, self.F, self.dF_dv = z, 0.0, 0.0
