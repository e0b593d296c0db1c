# Effort-performance fronts on the Fig. 8 impacts: the loop at rest at 60°, 90° and 180° takes
# fig08_impacts' 3 N m / 50 ms pulse at 1 s. Every knob value runs all three cases; effort is
# matched over them (the peak voltage here is the impact's answer, the loop starting at rest),
# performance is the mean IAE and the recovery to 1°. Knob ranges as fronts_steps.
description: fronts on the Fig. 8 impacts (60/90/180 deg), 8 knob values per controller
model: {links: 1, preset: paper_sec6}
controllers:
  - {type: fl_hinf}
  - {type: nl_hinf}
  - {type: lqr, label: lqr_i, integral: model}
  - {type: pid}
  - {type: fl, label: fl_lqr_i, outer: {type: lqr}, integral: model}
reference: {type: step, target_deg: [60, 90, 180]}
initial: {at_reference: true}
disturbances:
  - {type: impact, link: 1, at_s: 1.0, torque_Nm: 3.0, duration_s: 0.05}
duration_s: 6
front:
  points: 8
  factor: [0.3, 3]
  factors: {fl_hinf: [0.3, 100], nl_hinf: [0.01, 3], lqr_i: [0.03, 10], pid: [0.3, 3], fl_lqr_i: [0.01, 100]}
  variants: {fl_hinf: [{}, {degree: 2}]}
  x: peak_voltage_V:worst
  y: impact_recovery_s:mean
