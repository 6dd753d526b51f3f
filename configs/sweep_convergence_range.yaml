# The paper's convergence-range claim (section 6): the estimates converge only when they start
# within about 25 % of the true parameters. Initial error from 5 % to 50 % (all parameters
# over-estimated by the same fraction), 10 noise seeds per level; the success rate per level
# (status ok and converged) is in aggregates.csv.
#   gyro sweep configs/sweep_convergence_range.yaml -o runs/convergence_range
name: convergence_range
description: Success rate versus initial parameter error, 5 % to 50 %.
base: paper.yaml
grid:
  observer.initial_error: [0.05, 0.10, 0.15, 0.20, 0.25, 0.30, 0.35, 0.40, 0.45, 0.50]
seeds: 10
seed: 2011
