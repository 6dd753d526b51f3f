# How configs/paper.yaml's observer gains were chosen: the observer's velocity-row gains
# (l31, l42) and the random walk on Omega (its tracking-versus-noise trade), 20 seeds each.
#   gyro sweep configs/sweep_gains.yaml -o runs/gains
name: gains
description: Observer gain sweep on the paper's case.
base: paper.yaml
set:
  output.traces: false
grid:
  observer.l31: [5.0e3, 1.0e4, 2.0e4]
  observer.l42: [1.0e4, 1.5e4, 2.0e4]
  observer.process_noise.omega: [1.0e4, 3.0e4]
seeds: 20
seed: 7
