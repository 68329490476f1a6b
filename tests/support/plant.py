"""The plant tests' shared closed loop (no tests here): the paper's loop of section 5.1 in
its simplest form, a PD hold of the primary servo angle on its reference, an open-loop
secondary servo torque with a proportional feedback on the secondary servo speed (the
paper's anti-stick velocity feedback; without it a torque step overshoots and friction
freezes the overshoot), a PI speed loop on the driving motor and the load torque applied
by the load motor."""
from plant.model import Actuation, Plant
from plant.params import load_params

PARAMS = load_params()


class Loop:
    """Closed loop around a Plant (see the module docstring); all gains SI."""

    def __init__(self, plant: Plant, omega_p=None, T_load=0.0, T_ms=0.0,
                 Kp=5.0, Kd=0.02, Kv=0.005, Kw=5.0, Kiw=50.0):
        self.p = plant
        s = plant.sensors
        self.theta_ref = s["theta_mp"]
        self.theta_rate = 0.0                      # reference rate [rad/s]
        self.omega_ms_ref = 0.0
        self.omega_ref = s["omega_p"] if omega_p is None else omega_p
        self.T_load, self.T_ms = T_load, T_ms
        self.Kp, self.Kd, self.Kv, self.Kw, self.Kiw = Kp, Kd, Kv, Kw, Kiw
        self.i_w = 0.0
        dl = plant.params.driveline
        self.load_to_motor = dl.final_drive_ratio / dl.fixed_gear_ratio

    def act(self) -> Actuation:
        s, h = self.p.sensors, self.p.h
        self.theta_ref += self.theta_rate * h
        T_mp = self.Kp * (self.theta_ref - s["theta_mp"]) + self.Kd * (self.theta_rate - s["omega_mp"])
        T_ms = self.T_ms - self.Kv * (s["omega_ms"] - self.omega_ms_ref)
        e = self.omega_ref - s["omega_d"]
        self.i_w += self.Kiw * e * h
        T_d = self.Kw * e + self.i_w
        return Actuation(T_mp=T_mp, T_ms=T_ms, T_d=T_d, T_l=-self.T_load * self.load_to_motor)

    def run(self, seconds: float, every: float = 0.0, until=None):
        """Step for ``seconds``; with ``every`` > 0 return [(t, truth, sensors)] samples."""
        out, n = [], int(round(seconds / self.p.h))
        k_every = max(1, int(round(every / self.p.h))) if every else 0
        for i in range(n):
            self.p.step(self.act())
            if k_every and (i + 1) % k_every == 0:
                out.append((self.p.t, self.p.truth, self.p.sensors))
            if until is not None and until(self.p):
                break
        return out


def clamp_up(friction=True, T_ms=0.2, omega_p=150.0, T_load=0.0, r_g=0.5, dt=1e-3, ramp=0.2):
    """Plant at r_g and omega_p, T_ms ramped from 0 in ``ramp`` s and held 0.8 s."""
    pl = Plant(PARAMS, dt=dt, r_g=r_g, omega_p=omega_p, friction=friction)
    loop = Loop(pl, T_load=T_load)
    n = int(round(ramp / dt))
    for i in range(n):
        loop.T_ms = T_ms * (i + 1) / n
        pl.step(loop.act())
    loop.run(0.8)
    return pl, loop
