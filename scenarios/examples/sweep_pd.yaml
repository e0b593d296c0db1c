# Robustness of the PD loop to the link mass (paper Fig. 10 style): the plant's mass is scaled,
# the controller keeps the nominal model (m = 0.7 kg) for its gravity compensation.
description: single link, pd, 90 deg step, link mass x0.5 / x1 / x1.5
model: {links: 1, preset: paper_sec6}
controllers:
  - {type: pd, kp: 80, kd: 15}
reference: {type: step, target_deg: 90}
duration_s: 8
sweep:
  scale: {link.mass: [0.5, 1.0, 1.5]}
