"""Commands and measurements shared by the device-layer and bus tests (no tests here): one
value for every signal the rig sends and every signal the devices send."""

COMMANDS = {"T_mp": 1.25, "T_ms": 0.2, "en_mp": True, "en_ms": True, "T_d": 40.0,
            "T_l": -20.0, "en_d": True, "en_l": True, "rig_state": 2}
MEASURED = {"theta_mp": -12.5, "omega_mp": 31.4, "T_mp_act": 0.8, "mp_status": 1,
            "theta_ms": 3.25, "omega_ms": -2.0, "T_ms_act": 0.21, "ms_status": 1,
            "omega_p": 150.0, "omega_s": 74.3, "theta_d": 0.0, "omega_d": 150.0,
            "T_d_act": 20.5, "d_status": 1, "theta_l": 0.0, "omega_l": 74.3,
            "T_l_act": -5.0, "l_status": 1, "T_in": 20.4, "T_ds": 80.0, "T_lm": 19.9,
            "estop": False}
