# A compact (C-segment) car for the rig's road-load emulation (docs/procedures.md):
# a VW Golf VII 1.4 TSI / Toyota Corolla class car, read by rig/procedures/vehicle.py.
# Every parameter: {value, unit, source: paper|derived|estimate, note: provenance}.
# F_road(v) = f0 + f1 v + f2 v^2 (+ m g sin(grade)) is the coast-down form of
# 40 CFR 1066.210(d) and UN GTR No. 15 (WLTP) Annex 4.
#
# Cross-checks with public coast-down / dynamometer figures:
#  - UN ECE R83 Annex 4a (NEDC), table of road load by inertia class: class 1250 kg
#    (reference mass 1190-1305 kg) absorbs 302 N at 80 km/h; this file gives
#    F(80 km/h) = 133 + 0.37 x 22.22^2 = 316 N (+5 %).
#  - EPA ALPHA model's default passenger car (ETW 1588 kg): coast-down targets
#    A = 30 lbf = 133 N, B = 0, C = 0.02 lbf/mph^2 = 0.445 N/(m/s)^2.
name: compact
description: >
  C-segment car with a CVT, about 1250 kg reference mass, 205/55 R16 tyres; the final
  drive chosen so that the NEDC fits the rig (omega_s <= 391 rad/s at 120 km/h).
vehicle:
  m_vehicle: {value: 1290.0, unit: kg, source: estimate, note: "R83 Annex 4a inertia class 1250 kg (reference mass 1190-1305 kg: unladen 1190-1205 kg + 100 kg) plus 3 % for the rotating wheels and tyres (4 x 0.9 kg m^2 / r_wheel^2 = 38 kg)"}
  f0:        {value: 133.0, unit: N, source: estimate, note: "tyre rolling resistance, C_rr = 0.0105 (EU tyre label class C-E) x m g; equals EPA ALPHA's default A = 30 lbf"}
  f1:        {value: 0.0, unit: N s/m, source: estimate, note: "0 as in GTR 15's default road load and most EU coast-down fits of this class"}
  f2:        {value: 0.37, unit: N s^2/m^2, source: estimate, note: "aerodynamic drag 1/2 rho C_d A = 0.5 x 1.2 kg/m^3 x 0.28 x 2.19 m^2 (Golf VII: C_d 0.27-0.29, frontal area 2.19 m^2)"}
  r_wheel:   {value: 0.307, unit: m, source: derived, note: "205/55 R16: unloaded radius 0.316 m (16 in rim + 0.55 x 205 mm) x 0.97 dynamic rolling radius"}
  i_final:   {value: 3.6, unit: "1", source: estimate, note: "chosen for the rig, not the car's: at 120 km/h (NEDC's top speed) omega_s = 3.6 x 33.3 / 0.307 = 391 rad/s, 13 % under limits.omega_s.soft (450 rad/s) and the load motor's 500 rad/s; with r_g 0.45 (LOW) and omega_p >= 105 rad/s the engine line reaches down to 14 km/h"}
