"""Clamping forces of the pushbelt variator from belt elongation and torque (section 4,
eqs 24-31): tension S, compression Q, active arcs, F_p and F_s in UD, UR, OD, OR.

Parameters: the ``variator:`` section of configs/plant/empact.yaml.
"""
from __future__ import annotations

from dataclasses import dataclass

from plant.config import Section
from plant.params import param

__all__ = ["VariatorParams"]


@dataclass(frozen=True)
class VariatorParams:
    """Belt parameters of the clamping force model.

    EA                axial stiffness of the ring package [N]
    mu_1              band-element friction coefficient [-]
    delta_R           band radius minus rocking-edge radius [m] (eq 29)
    m_belt            belt mass per length, rings + elements [kg/m]
    element_fraction  share of m_belt in the elements [-] (the rest: bands)
    v_ring            regularisation speed of the band-element slip [m/s]
    arc_newton        Newton corrections after the explicit arc approximation [-] (0: paper)
    """
    EA: float
    mu_1: float
    delta_R: float
    m_belt: float
    element_fraction: float
    v_ring: float
    arc_newton: int

    @classmethod
    def from_section(cls, sec: Section) -> "VariatorParams":
        p = cls(EA=param(sec, "EA", "N", min=1e4, max=1e9),
                mu_1=param(sec, "mu_1", "1", min=0.0, max=0.5),
                delta_R=param(sec, "delta_R", "m", min=0.0, max=0.01),
                m_belt=param(sec, "m_belt", "kg/m", min=0.0, max=20.0),
                element_fraction=param(sec, "element_fraction", "1", min=0.0, max=1.0),
                v_ring=param(sec, "v_ring", "m/s", positive=True, max=10.0),
                arc_newton=int(param(sec, "arc_newton", "1", choices=(0.0, 1.0, 2.0, 3.0))))
        sec.done()
        return p
