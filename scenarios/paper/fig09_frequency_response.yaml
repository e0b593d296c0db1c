# Paper §6.2, Fig. 9: frequency response of the feedback-linearized loop. Theory (four repeated
# poles): y/y_d = k0 / (s^4 + k3 s^3 + k2 s^2 + k1 s + k0) with the outer loop's gains (default
# poles: four at -6 rad/s). Measured here: q_ref -> q_link in MuJoCo, from a small multisine
# (12 components of 0.5 deg, Schroeder phases) around 90 deg, on the frequency grid
# f_k = n_k * 0.125 Hz so that the fit window [8 s, 16 s] holds whole periods of every component.
# The window starts at 8 s because the paper loop's slowest poles (about 0.27 Hz, lightly damped)
# take that long to forget the start: fitted from 2 s, the measurement and the linearised model
# differ by 3.4 dB; from 8 s by 0.02 dB.
# feedforward: false, so the reference enters as a moving set-point (no derivatives of q_ref),
# which is the loop whose theory has four repeated poles.
#   fl_paper  the paper's linearization (4-chain, D-terms left as disturbance w7, w8)
#   fl_exact  the exact linearization (flat output y = q + a q' + b theta)
description: paper Fig. 9, multisine 0.125-3 Hz around 90 deg, fl paper vs exact linearization
model: {links: 1, preset: paper_sec6}
controllers:
  - {type: fl, label: fl_paper, linearization: paper, feedforward: false}
  - {type: fl, label: fl_exact, linearization: exact, feedforward: false}
initial: {q_link_deg: 90}
reference:
  type: multisine
  offset_deg: 90
  amplitude_deg: 0.5
  frequencies_hz: [0.125, 0.25, 0.375, 0.5, 0.625, 0.75, 0.875, 1.0, 1.25, 1.5, 2.0, 3.0]
duration_s: 16
