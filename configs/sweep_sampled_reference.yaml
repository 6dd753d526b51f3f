# The continuous-control reference for configs/sweep_sampled.yaml, at each sample rate.
#   gyro sweep configs/sweep_sampled_reference.yaml -o runs/sampled_reference
name: sampled_reference
description: Continuous control at the sampled sweep's sample rates.
base: paper.yaml
set:
  noise.reference_rate_hz: 200000.0
grid:
  simulation.sample_rate: [50000.0, 100000.0, 200000.0, 500000.0, 1000000.0]
seeds: 3
seed: 2011
