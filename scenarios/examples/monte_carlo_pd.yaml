# Monte Carlo over the paper's tolerances (Tables I-II: mass 9 %, COM 6 %, inertias 3-4 %, ...):
# each sample draws every parameter uniformly within its tolerance, reproducibly from the seed.
description: single link, pd, 90 deg step, 4 Monte Carlo samples within the paper's tolerances
model: {links: 1, preset: paper_sec6}
controllers:
  - {type: pd, kp: 80, kd: 15}
reference: {type: step, target_deg: 90}
duration_s: 6
monte_carlo: {samples: 4, seed: 1}
