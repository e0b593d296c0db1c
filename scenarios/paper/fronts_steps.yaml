# Effort-performance fronts on the Fig. 5-7 steps (90°, 120°, 180° on the nominal plant): every
# controller's effort knob swept over a log range, each knob value run on all three steps, so
# that effort is matched over the whole task set (worst-case peak voltage, mean energy, mean
# TV) rather than at one calibration point. fl_hinf also at degree 2 (the linear H-infinity
# law on the same chain), which tells the Taylor series' own effect apart from the method's.
# Knobs: r (fl_hinf, nl_hinf, lqr; effort falls as r rises), the outer-loop bandwidth of fl
# (every pole p -> w p), the gain scale of pd. Ranges: from well below to well above 150 V at
# 180° for each (fig05_07_matched's calibration: fl_hinf r x4, nl_hinf r x0.11, fl w x0.45,
# lqr r x1.1, pd x0.6).
description: fronts on the Fig. 5-7 steps (90/120/180 deg), 8 knob values per controller
model: {links: 1, preset: paper_sec6}
controllers:
  - {type: fl_hinf}
  - {type: nl_hinf}
  - {type: fl, linearization: exact}
  - {type: lqr}
  - {type: pd, kp: 80, kd: 15}
reference: {type: step, target_deg: [90, 120, 180]}
duration_s: 8
front:
  points: 8
  factor: [0.3, 3]
  factors: {fl_hinf: [0.3, 100], nl_hinf: [0.01, 3], fl: [0.3, 1.0], lqr: [0.03, 10], pd: [0.2, 3]}
  variants: {fl_hinf: [{}, {degree: 2}]}
  x: peak_voltage_V:worst
  y: iae_rad_s:mean
