"""Shared helpers of the controller tests (no tests here).

``plant_params()`` loads configs/plant/empact.yaml; while that file has no traction
section yet (plant/traction.py reads it), a test section with the reference numbers of
model-reference.md is appended so the slip logic can be tested.
"""
from functools import lru_cache

from controllers.gains import load_gains
from plant.params import default_path, load_params

# name: r_g, mu_max, nu_max, k_micro, mu_inf, nu_w (model-reference.md, traction table)
_CURVES = {"LOW": (0.4, 0.09, 0.0175, 2.0, 0.09, 0.03),
           "MED": (1.1, 0.10, 0.025, 2.0, 0.09, 0.03),
           "OD": (2.26, 0.105, 0.035, 2.0, 0.095, 0.03)}
_KEYS = ("r_g", "mu_max", "nu_max", "k_micro", "mu_inf", "nu_w")
TEST_TRACTION = "\ntraction:\n  omega_eps: {value: 2.0, unit: rad/s, source: estimate}\n  curves:\n" + "".join(
    f"    {name}:\n" + "".join(f'      {k}: {{value: {v}, unit: "1", source: estimate}}\n'
                             for k, v in zip(_KEYS, row))
    for name, row in _CURVES.items())


@lru_cache(maxsize=None)
def plant_params():
    p = load_params()
    if p.traction is None:
        text = default_path().read_text(encoding="utf-8") + TEST_TRACTION
        p = load_params(default_path(), text=text)
    return p


@lru_cache(maxsize=None)
def gains():
    return load_gains()


def still_meas(r_g=1.0, omega_p=150.0, nu=0.0, T_ms=0.2, kin=None, **over):
    """A Measurements dict of a rig running steadily at ratio r_g and slip nu."""
    from plant.kinematics import Kinematics
    kin = kin or Kinematics(plant_params())
    th_mp, th_ms = kin.servo_angles_for_ratio(r_g)
    m = {"theta_mp": th_mp, "omega_mp": 0.0, "T_mp_act": 0.0, "mp_status": 0,
         "theta_ms": th_ms, "omega_ms": 0.0, "T_ms_act": T_ms, "ms_status": 0,
         "omega_p": omega_p, "omega_s": (1.0 - nu) * r_g * omega_p,   # eq 18
         "theta_d": 0.0, "omega_d": omega_p, "T_d_act": 0.0, "d_status": 0,
         "theta_l": 0.0, "omega_l": 0.0, "T_l_act": 0.0, "l_status": 0,
         "T_in": 0.0, "T_ds": 0.0, "T_lm": 0.0, "estop": False}
    m.update(over)
    return m


def setpoints(**over):
    sp = {"r_g": 1.0, "shift_rate": 0.002, "omega_p": 150.0, "T_load": 20.0, "T_ms": 0.2,
          "clamp_mode": "open_loop", "nu": 0.02}
    sp.update(over)
    return sp
