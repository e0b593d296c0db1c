# Two-link chain (both joints paper_table), PD on each motor; angles are relative (joint 2 turns
# link 2 against link 1). target_deg: one inner list per run, one angle per link. paper_table
# (m = 0.12 kg) because the PD with gravity compensation needs the spring stiffer than the
# gravity gradient (Tomei 1991): K = 3.33 N m/rad > (m1 lc1 + m2 (l1 + lc2)) g = 1.9 N m/rad here,
# while two paper_sec6 links (7.5 N m/rad) fall over.
description: two links, pd, steps to (90, 0) and (45, 45) deg
model: {links: 2, preset: paper_table}
overrides:
  friction.coulomb: 0.1
controllers:
  - {type: pd, kp: 80, kd: 15}
reference:
  type: step
  target_deg:
    - [90, 0]
    - [45, 45]
duration_s: 6
