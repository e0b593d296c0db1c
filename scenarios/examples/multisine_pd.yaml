# Small multisine around 90° for frequency-response measurement (paper Fig. 9 style): Schroeder
# phases, 4° per component; read q_ref and q_link from the npz and fit the FRF offline.
description: single link, pd, multisine of 5 components (0.1-1 Hz) around 90 deg
model: {links: 1, preset: paper_sec6}
controllers:
  - {type: pd, kp: 80, kd: 15}
initial: {q_link_deg: 90}
reference:
  type: multisine
  offset_deg: 90
  amplitude_deg: 4
  frequencies_hz: [0.1, 0.2, 0.3, 0.5, 1.0]
duration_s: 10
