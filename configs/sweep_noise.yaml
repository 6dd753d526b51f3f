# Velocity-measurement noise from 5 to 80 um/s (the paper's case has 20 um/s, "0.1 % FSO"),
# doubling at each level, 10 noise seeds per level.
#   gyro sweep configs/sweep_noise.yaml -o runs/noise
name: noise
description: Angle and parameter errors versus measurement noise, 5 to 80 um/s.
base: paper.yaml
grid:
  noise.sigma: [5.0e-6, 1.0e-5, 2.0e-5, 4.0e-5, 8.0e-5]
seeds: 10
seed: 2011
