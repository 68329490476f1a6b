# Empact CVT plant parameters (Klaassen et al., 2008), SI units throughout.
#
# Every parameter is a mapping
#     NAME: {value: NUMBER, unit: TEXT, source: paper|derived|estimate, note: TEXT}
# value    the number, in the SI unit named by `unit` (the reader checks the unit text
#          against the one the code expects, so a value in mm or deg is refused);
# source   paper    = stated in the seed paper,
#          derived  = follows from paper numbers by the arithmetic in `note`,
#          estimate = public data of a similar VDT pushbelt variator, typical literature
#                     values, or fitted to the paper's figures (plant/fit.py); replace
#                     it when better data appears;
# note     optional: where the number comes from.
# Sections are read by plant/params.py (geometry, actuation, driveline, inertia,
# stiffness, damping) and by plant/traction.py, plant/variator.py, plant/friction.py
# (traction, variator, friction). Unknown keys are errors.

geometry:                      # variator geometry, eqs 11-12
  a:    {value: 0.155, unit: m, source: estimate, note: "shaft distance, VDT-type belt (model-reference.md)"}
  R0:   {value: 0.05589, unit: m, source: estimate, note: "running radius at r_g = 1 (model-reference.md)"}
  L0:   {value: 0.6611672268182671, unit: m, source: derived, note: "L0 = 2a + 2 pi R0 (paper, below eq 11); checked against a and R0 (1 um)"}
  beta: {value: 0.19198621771937624, unit: rad, source: estimate, note: "pulley wedge angle 11 deg"}

actuation:                     # Empact actuation chain, eqs 1-10
  s:              {value: 6.366197723675814e-04, unit: m/rad, source: derived, note: "spindle pitch 4 mm/rev (paper) / 2 pi"}
  z:              {value: 2.0, unit: "1", source: derived, note: "annulus/sun radius ratio: 0.2 Nm -> 10 kN, F_s = 64 T_ms / (s z) (model-reference.md)"}
  spindle_sign_p: {value: 1, unit: "1", source: paper, note: "primary spindle pitch +s (eq 9)"}
  spindle_sign_s: {value: -1, unit: "1", source: paper, note: "secondary spindle pitch -s (eq 10)"}
  axial_dir_s:    {value: -1, unit: "1", source: derived, note: "the secondary movable sheave closes in the negative global axial direction (sheaves on opposite sides), so that M_p alone shifts both pulleys and the primary servo carries only s z (F_p - F_s) (paper sections 2, 3.3); see plant/kinematics.py"}
  worm_ratio:     {value: 20.0, unit: "1", source: estimate, note: "worm M_p -> ratio ring; 2 mm/s shift = 31 rad/s at M_p"}
  planetary_ratio: {value: 16.0, unit: "1", source: paper, note: "secondary servo planetary reduction 1:16"}
  chain_ratio:    {value: 4.0, unit: "1", source: paper, note: "secondary chain reduction 1:4"}

driveline:                     # test set-up of Figure 2
  final_drive_ratio: {value: 4.0, unit: "1", source: estimate, note: "final drive reduction of the CVT (differential locked); not given in the paper"}
  fixed_gear_ratio:  {value: 4.0, unit: "1", source: estimate, note: "fixed gear between driveshaft and load motor, chosen equal to the final drive so that omega_l = omega_s when rigid (it matches the load motor to the driving motor, paper section 2)"}
