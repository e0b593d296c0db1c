# Paper §6.1, Fig. 5-7: steps of the single link (m = 0.7 kg, L = 0.55 m: preset paper_sec6)
# from hanging down to 90°, 120° and 180° (upright, unstable open loop).
#   fl_hinf  the paper's proposal: feedback linearization (the paper's 4-chain, eq. 41-43) +
#            Taylor-series nonlinear H-inf; settings: controllers/hinf.py defaults (gamma 20,
#            degree 4, q1 5, q2 1, q6 5 (integral), r 1e-3, drift f_L = eq. 46's A).
#   nl_hinf  the paper's comparator: the same series on the nonlinear plant (no linearization),
#            holding voltage as feed-forward; controllers/hinf.py defaults (r 0.1 V^-2).
# Baselines the paper lacks: exact feedback linearization (flat output, four poles at the
# default -6 rad/s), LQR on the plant linearised at the target, motor-side PD with gravity
# compensation (the gains of examples/step_pd). No voltage limit (the paper gives none).
description: paper Fig. 5-7, steps to 90/120/180 deg, fl_hinf vs nl_hinf (+ fl exact, lqr, pd)
model: {links: 1, preset: paper_sec6}
controllers:
  - {type: fl_hinf}
  - {type: nl_hinf}
  - {type: fl, linearization: exact}
  - {type: lqr}
  - {type: pd, kp: 80, kd: 15}
reference: {type: step, target_deg: [90, 120, 180]}
duration_s: 8
