# The start-up fit (observer.startup_fit_s) against the time it is made, 20 seeds, both
# observers; the rate is zero until 0.5 s, so every fit time keeps the fit's constant-rate
# assumption.
#   gyro sweep configs/sweep_startup_fit.yaml -o runs/startup_fit
name: startup_fit
description: The paper's case with a start-up fit at 0.1-0.49 s, Lyapunov and EKF.
base: paper_startup_fit.yaml
set:
  output.traces: false
grid:
  observer.kind: [lyapunov, ekf]
  observer.startup_fit_s: [0.1, 0.2, 0.3, 0.4, 0.45, 0.49]
seeds: 20
seed: 2011
