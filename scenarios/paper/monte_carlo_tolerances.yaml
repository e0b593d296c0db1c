# Not in the paper: a Monte Carlo over every tolerance of its Tables I-II at once (link mass 9 %,
# COM 6 %, link inertia 4 %, motor inertia 3 %, resistance 4 %, torque and back-emf constants
# 3 %, gravity 1 %; fjr_mj.params.TOLERANCES), each drawn uniformly, reproducibly from the seed.
# The controllers keep the nominal model. 200 samples x 2 steps x 5 controllers = 2000 runs:
# 200 samples, so that "0 of 200 diverged" bounds the rate below 1.8 % (95 %, Clopper-Pearson).
description: Monte Carlo, 200 samples within Tables I-II tolerances, steps to 90/180 deg
model: {links: 1, preset: paper_sec6}
controllers:
  - {type: fl_hinf}
  - {type: nl_hinf}
  - {type: fl, linearization: exact}
  - {type: lqr}
  - {type: pd, kp: 80, kd: 15}
reference: {type: step, target_deg: [90, 180]}
duration_s: 8
monte_carlo: {samples: 200, seed: 1}
