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

inertia:                       # kinetic energy of the bodies (eq 13); plant/linear.py
  J_d:         {value: 0.20, unit: kg m^2, source: estimate, note: "driving motor rotor (267 Nm, 81 kW class) and torque converter pump side"}
  J_p:         {value: 0.05, unit: kg m^2, source: estimate, note: "primary shaft, fixed and movable sheave (about 2.5 kg each), turbine side"}
  J_s:         {value: 0.03, unit: kg m^2, source: estimate, note: "secondary shaft, both sheaves, final drive pinion"}
  J_l:         {value: 0.20, unit: kg m^2, source: estimate, note: "load motor rotor and fixed gear, at the load motor"}
  J_mp:        {value: 4.0e-4, unit: kg m^2, source: estimate, note: "rotor of a 3.5 Nm brushed DC servo"}
  J_ms:        {value: 6.0e-5, unit: kg m^2, source: estimate, note: "rotor of a 0.6 Nm brushless DC servo"}
  J_planetary: {value: 1.0e-5, unit: kg m^2, source: estimate, note: "1:16 planetary gearhead at its input"}
  J_sprocket:  {value: 2.0e-5, unit: kg m^2, source: estimate, note: "small chain sprocket with the chain, at the gearhead output"}
  J_worm:      {value: 2.0e-5, unit: kg m^2, source: estimate, note: "steel worm shaft"}
  J_ring_p:    {value: 5.0e-3, unit: kg m^2, source: estimate, note: "ratio ring: annulus with the worm gear"}
  J_ring_s:    {value: 4.0e-3, unit: kg m^2, source: estimate, note: "secondary clamping ring: annulus with the large sprocket"}
  J_annulus:   {value: 2.0e-3, unit: kg m^2, source: estimate, note: "annulus ls, steel ring 60/70 mm, 15 mm wide"}
  J_sun:       {value: 1.2e-4, unit: kg m^2, source: estimate, note: "sun gear, steel ring 20/30 mm, 15 mm wide"}
  J_spindle:   {value: 1.0e-3, unit: kg m^2, source: estimate, note: "rotating part of the planetary roller spindle on suns rp and ls"}
  J_planet:    {value: 9.4e-6, unit: kg m^2, source: estimate, note: "planet, steel disc r = 15 mm, 15 mm wide"}
  m_planet:    {value: 0.083, unit: kg, source: estimate, note: "planet mass (orbital motion)"}
  n_planets:   {value: 3, unit: "1", source: estimate, note: "planets per set"}
  r_sun:       {value: 0.030, unit: m, source: estimate, note: "sun pitch radius; annulus z r_sun, planet orbit (z + 1) r_sun / 2"}
  J_carrier:   {value: 2.0e-3, unit: kg m^2, source: estimate, note: "combined carrier of the two sets on one shaft"}
  m_sheave_p:  {value: 2.0, unit: kg, source: estimate, note: "primary movable sheave"}
  m_sheave_s:  {value: 2.0, unit: kg, source: estimate, note: "secondary movable sheave"}
  m_nut:       {value: 0.5, unit: kg, source: estimate, note: "spindle nut and thrust bearing ring"}
  J_bend_p:    {value: 3.0e-3, unit: kg m^2, source: estimate, note: "sheave tilt inertia, m r^2 / 4"}
  J_bend_s:    {value: 3.0e-3, unit: kg m^2, source: estimate, note: "sheave tilt inertia, m r^2 / 4"}

stiffness:                     # the nine springs of the elastic energy (eq 14); plant/linear.py
  k_worm:      {value: 1.0, unit: N m/rad, source: estimate, note: "worm and bearings, at the primary servo"}
  k_chain:     {value: 1000.0, unit: N m/rad, source: estimate, note: "chain (longitudinally flexible, Mueller 2000), at the secondary annulus"}
  belt_EA:     {value: 6.0e6, unit: N, source: estimate, note: "2 x 9 rings 0.185 x 9.75 mm, E = 185 GPa (model-reference.md); spring EA/L0 on dL"}
  k_bearing_p: {value: 5.0e8, unit: N/m, source: estimate, note: "primary thrust bearing between the suns"}
  k_bearing_s: {value: 5.0e8, unit: N/m, source: estimate, note: "secondary thrust bearing between the suns"}
  k_bend_p:    {value: 3.0e6, unit: N m/rad, source: estimate, note: "primary pulley bending"}
  k_bend_s:    {value: 3.0e6, unit: N m/rad, source: estimate, note: "secondary pulley bending"}
  k_tc:        {value: 1000.0, unit: N m/rad, source: estimate, note: "torque converter lock-up damper"}
  k_ds:        {value: 40000.0, unit: N m/rad, source: estimate, note: "driveshaft, on the driveshaft angle"}

damping:                       # viscous losses of eq 15 (D_a); plant/linear.py
  tau_worm:    {value: 2.0e-4, unit: s, source: estimate, note: "damper of each spring = tau k"}
  tau_chain:   {value: 2.0e-4, unit: s, source: estimate}
  tau_belt:    {value: 2.0e-4, unit: s, source: estimate}
  tau_bearing: {value: 2.0e-4, unit: s, source: estimate}
  tau_bend:    {value: 2.0e-4, unit: s, source: estimate}
  tau_tc:      {value: 2.0e-4, unit: s, source: estimate}
  tau_ds:      {value: 2.0e-4, unit: s, source: estimate}
  b_d:         {value: 0.005, unit: N m s/rad, source: estimate, note: "driving motor bearings and windage"}
  b_l:         {value: 0.005, unit: N m s/rad, source: estimate, note: "load motor bearings and fixed gear"}
  b_p:         {value: 0.005, unit: N m s/rad, source: estimate, note: "primary shaft bearings and gears"}
  b_s:         {value: 0.005, unit: N m s/rad, source: estimate, note: "secondary shaft bearings and final drive"}
  b_mp:        {value: 1.0e-4, unit: N m s/rad, source: estimate, note: "primary servo rotor"}
  b_ms:        {value: 1.0e-5, unit: N m s/rad, source: estimate, note: "secondary servo rotor"}
  b_spindle:   {value: 0.002, unit: N m s/rad, source: estimate, note: "each spindle, on the sun-to-shaft rotation"}
