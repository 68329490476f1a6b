"""All of the rig's controllers in one step: Measurements + Setpoints -> Commands.

``RigControllers(gains, params, dt).update(meas, sp)`` runs, in this order: the estimates
(controllers/estimate.py), the rate-limited ratio reference, ratio control (T_mp), the
driver (setpoint drive_mode "driver": controllers/road_load.py), the load (T_l: the
T_load ramp, or with load_mode "road" the road-load emulation of the vehicle),
clamping / slip control (T_ms) and primary speed control (T_d, drive_mode "speed").
Keys are those of COMMON.md. The enable flags are the safety supervisor's business.
A change of drive_mode or load_mode is bumpless: the loop taking over starts from the
torque the one before it commanded.

Deterministic (the same inputs give the same outputs bit for bit), no clock (dt fixed at
construction), no I/O; plain floats so a step stays in the loop's budget (`rig bench
--json controllers`). ``reset(meas)`` makes the start bumpless: every loop continues from
the actuators' present torques and the ratio reference starts at the present ratio. The
first ``update`` resets by itself if ``reset`` was not called.

``step(meas, sp)`` is ``update`` without building the internals dict: the loop calls it
and reads ``internal_values()`` (the same figures as a tuple in INTERNAL_KEYS order) only
for the log. A caller that has already run ``self.est.update(meas)`` on this very
``meas`` passes ``estimated=True`` and the estimates are not computed twice.
"""
from __future__ import annotations

from plant.kinematics import Kinematics

from controllers.clamping import ClampingController
from controllers.estimate import Estimator
from controllers.gains import Gains
from controllers.ratio import RatioController, RatioReference, RatioTrim
from controllers.road_load import Driver, RoadLoad
from controllers.speed import LoadController, SpeedController

__all__ = ["RigControllers", "COMMAND_KEYS", "INTERNAL_KEYS"]

COMMAND_KEYS = ("T_mp", "T_ms", "T_d", "T_l")


class RigControllers:
    def __init__(self, gains: Gains, params, dt: float):
        if not dt > 0:
            raise ValueError(f"dt must be > 0, got {dt}")
        self.gains, self.params, self.dt = gains, params, float(dt)
        self.kin = kin = Kinematics(params)
        self.est = Estimator(kin, params)
        self.ref = RatioReference(kin, dt, gains.ratio.shift_rate_max)
        self.ratio = RatioController(gains.ratio, dt)
        self.trim = RatioTrim.from_gains(gains.ratio, dt)
        self.clamp = ClampingController(gains.clamping, gains.slip, kin, params, dt)
        # the rig's load side (load motor, fixed gear) at the secondary shaft
        J = params.inertia
        lr = params.driveline.load_ratio
        J_L = J.J_l * lr ** 2
        # the driveline the driving motor accelerates: motor, primary | secondary, load
        self.speed = SpeedController(gains.speed, dt, inertia=(J.J_d + J.J_p, J.J_s + J_L))
        self.load = LoadController(gains.load, lr, dt)
        self.road = RoadLoad(J_L, gains.road_load, gains.load.T_l_max * lr, dt)
        self.driver = Driver(gains.driver, gains.speed.T_d_max, gains.road_load.v_eps, dt)
        self._driving = self._road = False     # drive_mode driver, load_mode road active
        self._T_d = 0.0                        # the last driving torque commanded
        self._started = False

    def reset(self, meas: dict) -> None:
        """Bumpless start from the present state of the rig (a Measurements dict)."""
        est = self.est.update(meas)
        self.ref.reset(est.r_g)
        self.trim.reset(meas["theta_mp"] - self.ref.theta_mp_ref)  # what the rig holds now
        self.ratio.reset(meas["T_mp_act"], meas["theta_mp"], meas["theta_mp"])
        self.clamp.reset(meas["T_ms_act"], est.nu, est.T_s)
        self.load.reset(meas["T_l_act"])
        self.speed.reset(meas["T_d_act"], meas["omega_p"], self.ref.r_g_ref, self.load.T_load,
                         meas["omega_d"])
        self._driving = self._road = False
        self._T_d = float(meas["T_d_act"])
        self._started = True

    def update(self, meas: dict, sp: dict, estimated: bool = False) -> tuple[dict, dict]:
        """One control step -> (commands {T_mp, T_ms, T_d, T_l} [N m], internals)."""
        cmd = self.step(meas, sp, estimated)
        return cmd, dict(zip(INTERNAL_KEYS, self.internal_values()))

    def step(self, meas: dict, sp: dict, estimated: bool = False) -> dict:
        """One control step -> commands {T_mp, T_ms, T_d, T_l} [N m]. ``estimated``: the
        shared Estimator (``self.est``) was already updated with this ``meas``."""
        if not self._started:
            self.reset(meas)
        elif not estimated:
            self.est.update(meas)
        est = self.est
        ref = self.ref
        ref.update(sp["r_g"], sp["shift_rate"])
        trim = self.trim.update(ref.r_g_ref, est.r_g, ref.dth_mp_dr, ref.r_g_dot_ref == 0.0,
                                est.valid)
        ratio = self.ratio
        T_mp = ratio.update(ref.theta_mp_ref + trim, ref.omega_mp_ref, meas["theta_mp"],
                            meas["omega_mp"])
        driving = sp.get("drive_mode", "speed") == "driver"
        F_brake = 0.0
        if driving:
            if not self._driving:
                self.driver.reset(self._T_d, meas["omega_s"], est.r_g, sp)
            T_d, F_brake = self.driver.update(meas["omega_s"], est.r_g, sp)
        load = self.load
        if sp.get("load_mode", "torque") == "road":
            if not self._road:
                self.road.reset(meas["omega_s"], meas["omega_l"] / load.ratio, est.T_s,
                                load.T_load, sp)
                self._road = True
            T_load_sp = self.road.update(meas["omega_s"], meas["omega_l"] / load.ratio, est.T_s,
                                         sp, F_brake)
            T_l = load.direct(T_load_sp)
        else:
            self._road = False
            T_load_sp = sp["T_load"]
            T_l = load.update(T_load_sp)
        T_load = load.ref.y
        clamp = self.clamp
        T_ms = clamp.update(sp["T_ms"], sp.get("clamp_mode", "open_loop"), sp.get("nu", 0.0),
                            ref.omega_ms_ref, meas["omega_ms"], est.nu, meas["omega_p"],
                            ref.r_g_ref, est.T_s,
                            T_load_sp if abs(T_load_sp) > abs(T_load) else T_load)
        if not driving:
            if self._driving:
                self.speed.reset(self._T_d, meas["omega_p"], ref.r_g_ref, T_load,
                                 meas["omega_d"])
            T_d = self.speed.update(sp["omega_p"], meas["omega_p"], ref.r_g_ref, T_load,
                                    meas["omega_d"])
        self._driving = driving
        self._T_d = T_d
        return {"T_mp": T_mp, "T_ms": T_ms, "T_d": T_d, "T_l": T_l}

    def internal_values(self) -> tuple:
        """The loops' internals after the last step, in INTERNAL_KEYS order (for the log)."""
        est, ref, ratio, clamp, speed, load = (self.est, self.ref, self.ratio, self.clamp,
                                               self.speed, self.load)
        drv, road = self.driver, self.road
        trim = self.trim.theta
        rp, sl, sp_pid = ratio.pid, clamp.slip, speed.pid
        slp = sl.pid
        return (
            est.r_g, est.nu, est.F_s, est.T_s, 1.0 if est.valid else 0.0,
            ref.r_g_ref, ref.r_g_dot_ref, ref.x_p_dot_ref,
            ref.theta_mp_ref + trim, trim, ref.omega_mp_ref, ref.omega_ms_ref,
            rp.e, rp.p, rp.i, rp.d, ratio.T_ff, 1.0 if rp.saturated else 0.0,
            float(clamp.mode), clamp.T_ol, clamp.base.y, clamp.fb, clamp.fric,
            1.0 if clamp.saturated else 0.0,
            clamp.nu_ref, sl.nu_f, slp.e, slp.p, slp.i, sl.u_n,
            1.0 if slp.saturated else 0.0, sl.T_ff, sl.T_base, sl.T_s_est, clamp.hold,
            speed.w_ref, sp_pid.e, sp_pid.p, sp_pid.i, speed.T_ff,
            1.0 if sp_pid.saturated else 0.0,
            load.ref.y, 1.0 if load.saturated else 0.0,
            drv.v if self._driving else road.v, drv.F, drv.F_ff, drv.F_brake, drv.pid.i,
            road.v, road.F_road, road.T_ff,
        )


INTERNAL_KEYS = ("r_g_est", "nu_est", "F_s_est", "T_s_est", "est_valid", "r_g_ref",
                 "r_g_dot_ref", "x_p_dot_ref", "theta_mp_ref", "theta_mp_trim", "omega_mp_ref",
                 "omega_ms_ref", "ratio_e", "ratio_p", "ratio_i", "ratio_d", "ratio_ff",
                 "ratio_sat", "clamp_mode", "T_ms_ol", "clamp_base", "clamp_fb",
                 "clamp_fric", "clamp_sat", "nu_ref", "nu_f", "slip_e", "slip_p", "slip_i",
                 "slip_u", "slip_sat", "slip_T_ff", "slip_T_base", "slip_T_s", "slip_hold",
                 "omega_p_ref", "speed_e", "speed_p", "speed_i", "speed_ff", "speed_sat",
                 "T_load_ref", "load_sat",
                 "v_vehicle_meas", "drive_F", "drive_F_ff", "drive_F_brake", "drive_i",
                 "road_v", "road_F", "road_T_ff")
