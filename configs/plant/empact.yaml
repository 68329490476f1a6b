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
  J_d:         {value: 0.26103, unit: kg m^2, source: estimate, note: "fitted by plant/fit.py to the paper's eigenfrequencies and root locus (sections 3.3-3.4); prior 0.2: 267 Nm / 81 kW motor rotor (0.1-0.3) + converter pump"}
  J_p:         {value: 0.029922, unit: kg m^2, source: estimate, note: "fitted by plant/fit.py to the paper's eigenfrequencies and root locus (sections 3.3-3.4); prior 0.05: shaft + two sheaves of 2-3 kg at r <= 80 mm + turbine"}
  J_s:         {value: 0.008, unit: kg m^2, source: estimate, note: "fitted by plant/fit.py to the paper's eigenfrequencies and root locus (sections 3.3-3.4); prior 0.02: shaft + two sheaves + final drive pinion"}
  J_l:         {value: 0.24797, unit: kg m^2, source: estimate, note: "fitted by plant/fit.py to the paper's eigenfrequencies and root locus (sections 3.3-3.4); prior 0.2: load motor rotor + fixed gear"}
  J_mp:        {value: 0.00037109, unit: kg m^2, source: estimate, note: "fitted by plant/fit.py to the paper's eigenfrequencies and root locus (sections 3.3-3.4); prior 0.0004: 3.5 Nm brushed DC servo rotor, 1-15 kg cm^2"}
  J_ms:        {value: 2.3886e-05, unit: kg m^2, source: estimate, note: "fitted by plant/fit.py to the paper's eigenfrequencies and root locus (sections 3.3-3.4); prior 6e-05: 0.6 Nm brushless servo rotor, 0.2-2.5 kg cm^2"}
  J_planetary: {value: 1.0e-5, unit: kg m^2, source: estimate, note: "1:16 planetary gearhead at its input"}
  J_sprocket:  {value: 2.0e-5, unit: kg m^2, source: estimate, note: "small chain sprocket with the chain, at the gearhead output"}
  J_worm:      {value: 2.0e-5, unit: kg m^2, source: estimate, note: "steel worm shaft"}
  J_ring_p:    {value: 0.0057561, unit: kg m^2, source: estimate, note: "fitted by plant/fit.py to the paper's eigenfrequencies and root locus (sections 3.3-3.4); prior 0.005: ratio ring with the worm gear"}
  J_ring_s:    {value: 0.002, unit: kg m^2, source: estimate, note: "fitted by plant/fit.py to the paper's eigenfrequencies and root locus (sections 3.3-3.4); prior 0.004: clamping ring with the large sprocket"}
  J_annulus:   {value: 2.0e-3, unit: kg m^2, source: estimate, note: "annulus ls, steel ring 60/70 mm, 15 mm wide"}
  J_sun:       {value: 1.2e-4, unit: kg m^2, source: estimate, note: "sun gear, steel ring 20/30 mm, 15 mm wide"}
  J_spindle:   {value: 0.0014384, unit: kg m^2, source: estimate, note: "fitted by plant/fit.py to the paper's eigenfrequencies and root locus (sections 3.3-3.4); prior 0.003: roller-screw nut, 2-3 kg, OD 80-90 mm"}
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

stiffness:                     # elastic energy (eq 14), plant/linear.py; the ninth spring, the belt, is variator.EA / L0
  k_worm:      {value: 1.0991, unit: N m/rad, source: estimate, note: "fitted by plant/fit.py to the paper's eigenfrequencies and root locus (sections 3.3-3.4); prior 1: worm, bearings, coupling at the servo"}
  k_chain:     {value: 1059.5, unit: N m/rad, source: estimate, note: "fitted by plant/fit.py to the paper's eigenfrequencies and root locus (sections 3.3-3.4); prior 1000: chain span at the clamping ring"}
  k_bearing_p: {value: 1e+09, unit: N/m, source: estimate, note: "fitted by plant/fit.py to the paper's eigenfrequencies and root locus (sections 3.3-3.4); prior 5e+08: thrust bearing, 1e8-1e9 N/m"}
  k_bearing_s: {value: 1e+09, unit: N/m, source: estimate, note: "fitted by plant/fit.py to the paper's eigenfrequencies and root locus (sections 3.3-3.4); prior 5e+08: thrust bearing, 1e8-1e9 N/m"}
  k_bend_p:    {value: 8.2901e+06, unit: N m/rad, source: estimate, note: "fitted by plant/fit.py to the paper's eigenfrequencies and root locus (sections 3.3-3.4); prior 3e+06: pulley tilt stiffness (shaft, bearings, sheave)"}
  k_bend_s:    {value: 8.29e+06, unit: N m/rad, source: estimate, note: "fitted by plant/fit.py to the paper's eigenfrequencies and root locus (sections 3.3-3.4); prior 3e+06: pulley tilt stiffness (shaft, bearings, sheave)"}
  k_tc:        {value: 676.97, unit: N m/rad, source: estimate, note: "fitted by plant/fit.py to the paper's eigenfrequencies and root locus (sections 3.3-3.4); prior 1000: lock-up damper springs"}
  k_ds:        {value: 15541, unit: N m/rad, source: estimate, note: "fitted by plant/fit.py to the paper's eigenfrequencies and root locus (sections 3.3-3.4); prior 40000: driveshaft behind a 4:1 final drive"}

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

traction:                      # traction curves mu(nu, r_g), eqs 16-18, Figure 4 (plant/traction.py)
  omega_eps: {value: 2.0, unit: rad/s, source: estimate, note: "slip regularisation: nu = (r_g omega_p - omega_s)/(r_g sqrt(omega_p^2 + omega_eps^2)); below ~2 rad/s the belt acts as a stiff viscous coupling"}
  scale:     {value: 1.0, unit: "1", source: estimate, note: "this belt's traction relative to the curves below: multiplies mu of eq 16 in the simulated belt (plant/model.py), 0.1-2; the controllers' model keeps the curves (campaigns vary it: docs/campaigns.md)"}
  curves:                      # analytic fit per curve of Figure 4 (Bonsen et al. 2003, omega_p = 225 rad/s); shape in plant/traction.py
    LOW:
      r_g:     {value: 0.4, unit: "1", source: paper, note: "Figure 4, LOW"}
      mu_max:  {value: 0.09, unit: "1", source: estimate, note: "maximum, about 0.09 (model-reference.md)"}
      nu_max:  {value: 0.0175, unit: "1", source: estimate, note: "slip at the maximum, 1.5-2 % (model-reference.md)"}
      k_micro: {value: 2.0, unit: "1", source: estimate, note: "micro-slip slope mu'(0) = k_micro mu_max/nu_max = 10.3"}
      mu_inf:  {value: 0.09, unit: "1", source: estimate, note: "flat in macro-slip (Figure 4: no decrease in LOW)"}
      nu_w:    {value: 0.04, unit: "1", source: estimate, note: "macro-slip width (no effect while mu_inf = mu_max)"}
    MED:
      r_g:     {value: 1.1, unit: "1", source: paper, note: "Figure 4, MED"}
      mu_max:  {value: 0.10, unit: "1", source: estimate, note: "maximum, about 0.10 (model-reference.md)"}
      nu_max:  {value: 0.025, unit: "1", source: estimate, note: "slip at the maximum, 2-3 % (model-reference.md)"}
      k_micro: {value: 2.0, unit: "1", source: estimate, note: "mu'(0) = 8 (reference Numerics: mu' about 9)"}
      mu_inf:  {value: 0.08, unit: "1", source: estimate, note: "falls in macro-slip (section 3.4: negative c_br beyond the maximum)"}
      nu_w:    {value: 0.04, unit: "1", source: estimate, note: "mu' about -0.3 at 4 % slip: small negative c_br there (section 3.4, Figure 5)"}
    OD:
      r_g:     {value: 2.26, unit: "1", source: paper, note: "Figure 4, OD"}
      mu_max:  {value: 0.105, unit: "1", source: estimate, note: "maximum, about 0.10-0.11 (model-reference.md)"}
      nu_max:  {value: 0.035, unit: "1", source: estimate, note: "slip at the maximum, 3-4 % (model-reference.md)"}
      k_micro: {value: 2.0, unit: "1", source: estimate, note: "mu'(0) = 6"}
      mu_inf:  {value: 0.08, unit: "1", source: estimate, note: "falls in macro-slip (section 3.4)"}
      nu_w:    {value: 0.05, unit: "1", source: estimate, note: "macro-slip width"}

stops:                         # mechanical end stops of the sheave stroke (plant/model.py)
  r_g_min: {value: 0.4, unit: "1", source: estimate, note: "stroke of a VDT-type variator, r_g 0.4 to 2.5, about 17.9 mm per pulley (model-reference.md)"}
  r_g_max: {value: 2.5, unit: "1", source: estimate, note: "as r_g_min"}
  secondary_margin: {value: 0.003, unit: m, source: estimate, note: "the secondary sheave's travel beyond the ratio range: clamping to 30 kN needs ~1-2 mm of it"}
  k:       {value: 2.0e+9, unit: N/m, source: estimate, note: "steel stop: 0.05 mm under 100 kN; far above the clamping stiffness (~5e7 N/m)"}
  c:       {value: 6.0e+4, unit: N s/m, source: estimate, note: "about half the critical damping of a ~2 kg sheave on k"}

variator:                      # clamping force model, section 4, eqs 24-31 (plant/variator.py)
  EA:               {value: 6.0e+6, unit: N, source: estimate, note: "ring package 2 x 9 rings 0.185 x 9.75 mm, E = 185 GPa (model-reference.md)"}
  mu_1:             {value: 0.06, unit: "1", source: estimate, note: "band-element friction, 0.04-0.08, no source (model-reference.md)"}
  delta_R:          {value: 0.001, unit: m, source: estimate, note: "band radius minus rocking-edge radius, 0.5-1.5 mm (model-reference.md)"}
  m_belt:           {value: 1.469, unit: kg/m, source: derived, note: "432 elements x 1.858 g / L0 = 1.214 kg/m + rings 3.25e-5 m^2 x 7850 kg/m^3 = 0.255 kg/m (model-reference.md)"}
  element_fraction: {value: 0.826, unit: "1", source: derived, note: "1.214 / 1.469: elements' share of the belt mass (centrifugal F_C vs F_B)"}
  v_ring:           {value: 0.005, unit: m/s, source: estimate, note: "band-element slip speed omega_p delta_R (1 - r_g) at which the band friction is fully developed (Coulomb regularisation)"}
  arc_newton:       {value: 1, unit: "1", source: estimate, note: "Newton steps on the exact eqs 30-31 after the paper's explicit second-order approximation (0 = the paper's form)"}

friction:                      # LuGre elements, section 5.1 (plant/friction.py); levels are first estimates, tuned so that F_s settles near 18 kN after T_ms 0.2 -> 0.4 Nm and T_mp ~ 0 when not shifting (section 5.2)
  elements:                    # kind: rotational (angle [rad], torque [N m]) or translational (m, N); load_c/load_s: level per unit of the load the caller passes (same unit)
    worm:                      # worm mesh, on the primary servo shaft theta_mp; load = torque the worm transmits there
      kind: rotational
      sigma0:  {value: 200.0, unit: N m/rad, source: estimate, note: "presliding about 1 mrad at 0.2 N m"}
      sigma1:  {value: 0.5, unit: N m s/rad, source: estimate, note: "bristle damping"}
      sigma2:  {value: 1.0e-4, unit: N m s/rad, source: estimate, note: "viscous"}
      Fc:      {value: 0.05, unit: N m, source: estimate, note: "no-load Coulomb level (paper 5.2: worm friction is high)"}
      Fs:      {value: 0.08, unit: N m, source: estimate, note: "no-load static level"}
      vs:      {value: 1.0, unit: rad/s, source: estimate, note: "Stribeck speed at the servo shaft"}
      load_c:  {value: 0.8, unit: "1", source: estimate, note: "worm efficiency about 55 %: near self-locking, holds the ratio ring so that T_mp ~ 0 when not shifting"}
      load_s:  {value: 1.1, unit: "1", source: estimate, note: "static > 1: the ring torque s z (F_p - F_s) cannot back-drive the worm"}
    spindle_p:                 # primary spindle, on the nut's axial motion relative to the sheave; load = axial force F_p
      kind: translational
      sigma0:  {value: 1.0e+8, unit: N/m, source: estimate, note: "presliding about 10 um at 1 kN"}
      sigma1:  {value: 2.0e+4, unit: N s/m, source: estimate, note: "bristle damping"}
      sigma2:  {value: 200.0, unit: N s/m, source: estimate, note: "viscous"}
      Fc:      {value: 20.0, unit: N, source: estimate, note: "no-load level"}
      Fs:      {value: 30.0, unit: N, source: estimate, note: "no-load static level"}
      vs:      {value: 1.0e-4, unit: m/s, source: estimate, note: "Stribeck speed of the nut"}
      load_c:  {value: 0.05, unit: "1", source: estimate, note: "screw friction per N of clamping force (paper 5.2: spindle friction is high)"}
      load_s:  {value: 0.07, unit: "1", source: estimate, note: "static level per N of clamping force"}
    spindle_s:                 # secondary spindle, as spindle_p; load = F_s
      kind: translational
      sigma0:  {value: 1.0e+8, unit: N/m, source: estimate, note: "presliding about 10 um at 1 kN"}
      sigma1:  {value: 2.0e+4, unit: N s/m, source: estimate, note: "bristle damping"}
      sigma2:  {value: 200.0, unit: N s/m, source: estimate, note: "viscous"}
      Fc:      {value: 20.0, unit: N, source: estimate, note: "no-load level"}
      Fs:      {value: 30.0, unit: N, source: estimate, note: "no-load static level"}
      vs:      {value: 1.0e-4, unit: m/s, source: estimate, note: "Stribeck speed of the nut"}
      load_c:  {value: 0.05, unit: "1", source: estimate, note: "with gears_s: about 2 kN short of 20 kN at T_ms = 0.4 Nm (paper 5.2: 18 kN)"}
      load_s:  {value: 0.07, unit: "1", source: estimate, note: "static level per N of clamping force"}
    gears_s:                   # secondary planetary 1:16 and chain 1:4, on the servo shaft theta_ms; load = servo torque
      kind: rotational
      sigma0:  {value: 50.0, unit: N m/rad, source: estimate, note: "presliding about 0.2 mrad at 0.01 N m"}
      sigma1:  {value: 0.02, unit: N m s/rad, source: estimate, note: "bristle damping"}
      sigma2:  {value: 1.0e-5, unit: N m s/rad, source: estimate, note: "viscous"}
      Fc:      {value: 0.005, unit: N m, source: estimate, note: "no-load level of the gearhead"}
      Fs:      {value: 0.007, unit: N m, source: estimate, note: "no-load static level"}
      vs:      {value: 1.0, unit: rad/s, source: estimate, note: "Stribeck speed at the servo shaft"}
      load_c:  {value: 0.05, unit: "1", source: estimate, note: "gearhead and chain efficiency about 95 %"}
      load_s:  {value: 0.06, unit: "1", source: estimate, note: "static level per N m transmitted"}
    bearings_p:                # primary shaft bearings and seals, on theta_p
      kind: rotational
      sigma0:  {value: 1.0e+4, unit: N m/rad, source: estimate, note: "presliding about 20 urad"}
      sigma1:  {value: 5.0, unit: N m s/rad, source: estimate, note: "bristle damping"}
      sigma2:  {value: 1.0e-3, unit: N m s/rad, source: estimate, note: "viscous (on top of D_a)"}
      Fc:      {value: 0.2, unit: N m, source: estimate, note: "catalogue-type rolling bearing and seal drag"}
      Fs:      {value: 0.3, unit: N m, source: estimate, note: "static level"}
      vs:      {value: 0.1, unit: rad/s, source: estimate, note: "Stribeck speed"}
      load_c:  {value: 0.0, unit: "1", source: estimate, note: "no load dependence"}
      load_s:  {value: 0.0, unit: "1", source: estimate, note: "no load dependence"}
    bearings_s:                # secondary shaft bearings and final drive, on theta_s
      kind: rotational
      sigma0:  {value: 1.0e+4, unit: N m/rad, source: estimate, note: "presliding about 20 urad"}
      sigma1:  {value: 5.0, unit: N m s/rad, source: estimate, note: "bristle damping"}
      sigma2:  {value: 1.0e-3, unit: N m s/rad, source: estimate, note: "viscous (on top of D_a)"}
      Fc:      {value: 0.2, unit: N m, source: estimate, note: "catalogue-type rolling bearing and seal drag"}
      Fs:      {value: 0.3, unit: N m, source: estimate, note: "static level"}
      vs:      {value: 0.1, unit: rad/s, source: estimate, note: "Stribeck speed"}
      load_c:  {value: 0.0, unit: "1", source: estimate, note: "no load dependence"}
      load_s:  {value: 0.0, unit: "1", source: estimate, note: "no load dependence"}

actuators:                     # drives of the test rig (paper section 2); plant/actuators.py
  servo_mp:                    # primary servo M_p: brushed DC, 48 V, torque-controlled amplifier
    T_cont: {value: 3.5, unit: N m, source: paper, note: "continuous torque (section 2)"}
    T_peak: {value: 8.75, unit: N m, source: estimate, note: "2.5 x continuous, usual for a brushed DC servo amplifier"}
    t_peak: {value: 2.0, unit: s, source: estimate, note: "peak allowance from cold (I2t)"}
    tau:    {value: 5.3e-4, unit: s, source: estimate, note: "current loop 300 Hz bandwidth: tau = 1/(2 pi 300 Hz)"}
  servo_ms:                    # secondary servo M_s: brushless DC, 48 V
    T_cont: {value: 0.6, unit: N m, source: paper, note: "continuous torque (section 2): about 30 kN clamping"}
    T_peak: {value: 1.8, unit: N m, source: estimate, note: "3 x continuous, usual for a brushless servo amplifier"}
    t_peak: {value: 1.0, unit: s, source: estimate, note: "peak allowance from cold (I2t)"}
    tau:    {value: 4.0e-4, unit: s, source: estimate, note: "current loop 400 Hz bandwidth"}
  inverter_d: &inverter         # driving motor and inverter, torque mode
    T_max:          {value: 267.0, unit: N m, source: paper, note: "section 2"}
    omega_max:      {value: 525.0, unit: rad/s, source: paper, note: "section 2"}
    P_max:          {value: 81000.0, unit: W, source: paper, note: "section 2; base speed 303 rad/s"}
    overspeed_band: {value: 10.0, unit: rad/s, source: estimate, note: "accelerating torque tapers to 0 from omega_max to omega_max + band"}
    tau:            {value: 0.003, unit: s, source: estimate, note: "inverter torque-loop lag, a few ms"}
  inverter_l: *inverter        # load motor: the same machine and inverter (section 2)
