# Do the estimates re-converge after the damping jump, given time? 2 s runs, the parameter
# errors scored 1.2-1.5 s after the jump, beside the same runs without it. 10 seeds.
#   gyro sweep configs/sweep_damping_jump_long.yaml -o runs/damping_jump_long
name: damping_jump_long
description: Every damping term doubles at 0.5 s (or not); 2 s runs; both observers, detector on.
base: paper_damping_jump.yaml
set:
  output.traces: false
  simulation.duration: 2.0
  metrics.param_window: [1.7, 2.0]
  observer.ekf.fading_memory_s: 0.003   # as in sweep_damping_jump.yaml
  observer.ekf.fading_decay_s: 0.02
grid:
  observer.kind: [lyapunov, ekf]
  plant.events:
    - []
    - [{time_s: 0.5, parameter: dxx, scale: 2.0}, {time_s: 0.5, parameter: dyy, scale: 2.0},
       {time_s: 0.5, parameter: dxy, scale: 2.0}]
seeds: 10
seed: 2011
