# The paper's Figs. 11-12: the damping rises suddenly at 0.5 s (a package leak). The paper
# does not give the size of the jump; here every damping term doubles (Q 940 -> 470).
name: paper_damping_jump
seed: 1
plant:
  events:
    - {time_s: 0.5, parameter: dxx, scale: 2.0}
    - {time_s: 0.5, parameter: dyy, scale: 2.0}
    - {time_s: 0.5, parameter: dxy, scale: 2.0}
observer:
  # The default process noise fades away (tau 0.1 s), after which the estimates cannot follow
  # a change any more: the angle then breaks down after the jump. Here it stays on, larger
  # for the damping terms that jump (measured: angle error std 2.6 deg against 160 deg with
  # the fading default; see the README).
  process_noise_decay_s: 0.0
  process_noise: {omega: 1.0e4, kxx_m: 1.0e-4, kyy_m: 1.0e-4, kxy_m: 1.0e-4, inv_m: 1.0e-4,
                  dxx_m: 1.0e-2, dyy_m: 1.0e-2, dxy_m: 1.0e-2}
metrics:
  angle_window: [0.5, 1.0]
  param_window: [0.7, 1.0]
  state_window: [0.005, 0.01]
reference:
  source: "Chi & Chen (2011), Figs. 11-12 (qualitative: estimates re-converge, a bias remains)"
