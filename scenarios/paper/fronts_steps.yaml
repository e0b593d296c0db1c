# Effort-performance fronts on the Fig. 5-7 steps (90°, 120°, 180° on the nominal plant): every
# controller's effort knob swept over a log range, each knob value run on all three steps, so
# that effort is matched over the whole task set (worst-case peak voltage, mean energy, mean
# TV) rather than at one calibration point. fl_hinf also at degree 2 (the linear H-infinity
# law on the same chain), which tells the Taylor series' own effect apart from the method's.
# The laws: the proposal and the comparator (with their model-referenced integral), and the
# baselines a control engineer would pick, each with integral action: lqr + the same integral
# (lqr_i), the motor-side pid of its tuning rule, exact fl + LQR outer loop + the integral
# (fl_lqr_i). Knobs: r (fl_hinf, nl_hinf, lqr_i; effort falls as r rises), pid's bandwidth
# fraction, the outer LQR's r of fl_lqr_i. Ranges: from well below to well above 150 V at 180°
# (fig05_07_matched's calibration: fl_hinf r x4, nl_hinf r x0.11, lqr r x1.1).
description: fronts on the Fig. 5-7 steps (90/120/180 deg), 8 knob values per controller
model: {links: 1, preset: paper_sec6}
controllers:
  - {type: fl_hinf}
  - {type: nl_hinf}
  - {type: lqr, label: lqr_i, integral: model}
  - {type: pid}
  - {type: fl, label: fl_lqr_i, outer: {type: lqr}, integral: model}
reference: {type: step, target_deg: [90, 120, 180]}
duration_s: 8
front:
  points: 8
  factor: [0.3, 3]
  factors: {fl_hinf: [0.3, 100], nl_hinf: [0.01, 3], lqr_i: [0.03, 10], pid: [0.3, 3], fl_lqr_i: [0.01, 100]}
  variants: {fl_hinf: [{}, {degree: 2}]}
  x: peak_voltage_V:worst
  y: iae_rad_s:mean
