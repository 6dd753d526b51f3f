# The paper's Figs. 11-12: the damping rises suddenly at 0.5 s (a package leak). The paper
# does not give the size of the jump; here every damping term doubles (Q 940 -> 470).
name: paper_damping_jump
seed: 1
plant:
  events:
    - {time_s: 0.5, parameter: dxx, scale: 2.0}
    - {time_s: 0.5, parameter: dyy, scale: 2.0}
    - {time_s: 0.5, parameter: dxy, scale: 2.0}
metrics:
  angle_window: [0.5, 1.0]
  param_window: [0.7, 1.0]
  state_window: [0.005, 0.01]
reference:
  source: "Chi & Chen (2011), Figs. 11-12 (qualitative: estimates re-converge, a bias remains)"
