# Effort-performance fronts under model mismatch (Fig. 10-12): the plant's link mass x0.5/x1.5
# and joint stiffness x0.8/x1.2 (their grid: 4 plants; the controllers keep the nominal model),
# steps to 90° and 160°. Effort is matched over all 8 tasks; performance is the mean IAE and
# the worst windowed residual at the end (8 s, the paper's horizon). Knob ranges as
# fronts_steps.
description: fronts under mismatch (mass x0.5/x1.5, K x0.8/x1.2; 90/160 deg), 8 knob values
model: {links: 1, preset: paper_sec6}
controllers:
  - {type: fl_hinf}
  - {type: nl_hinf}
  - {type: lqr, label: lqr_i, integral: model}
  - {type: pid}
  - {type: fl, label: fl_lqr_i, outer: {type: lqr}, integral: model}
reference: {type: step, target_deg: [90, 160]}
duration_s: 8
sweep:
  scale: {link.mass: [0.5, 1.5], joint.stiffness: [0.8, 1.2]}
front:
  points: 8
  factor: [0.3, 3]
  factors: {fl_hinf: [0.3, 100], nl_hinf: [0.01, 3], lqr_i: [0.03, 10], pid: [0.3, 3], fl_lqr_i: [0.01, 100]}
  variants: {fl_hinf: [{}, {degree: 2}]}
  x: peak_voltage_V:worst
  y: iae_rad_s:mean
