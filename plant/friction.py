"""LuGre friction elements of the actuation and driveline (paper section 5.1; Canudas de
Wit et al. 1995; Olsson et al. 1998), with a bristle update that is stable at h = 1 ms.

Parameters: the ``friction:`` section of configs/plant/empact.yaml.
"""
from __future__ import annotations

from dataclasses import dataclass

from plant.config import Section
from plant.params import param

__all__ = ["LuGreParams", "FrictionParams"]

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
                load_c=param(sec, "load_c", "1", min=0.0, max=1.0),
                load_s=param(sec, "load_s", "1", min=0.0, max=1.0))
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

    @classmethod
    def from_section(cls, sec: Section) -> "FrictionParams":
        elements = tuple(LuGreParams.from_section(n, s) for n, s in sec.sections("elements"))
        sec.done()
        return cls(elements=elements)
