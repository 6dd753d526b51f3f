# The convergence-range claim again, with every estimate off. A single number in
# observer.initial_error scales all physical parameters alike, which leaves k/m and d/m exact
# (only 1/m starts off, by -e/(1+e)); here only m is set off, to m/(1+e), so that 1/m and every
# k/m and d/m start e = 5 % .. 50 % too high. Same seeds as sweep_convergence_range.yaml.
#   gyro sweep configs/sweep_convergence_range_theta.yaml -o runs/convergence_range_theta
name: convergence_range_theta
description: Success rate versus initial error of every estimate (1/m, k/m, d/m), 5 % to 50 %.
base: paper.yaml
grid:
  observer.initial_error:  # {m: 1/(1+e) - 1} for e = 5 %, 10 %, ... 50 %
    - {m: -0.047619047619}
    - {m: -0.0909090909091}
    - {m: -0.130434782609}
    - {m: -0.166666666667}
    - {m: -0.2}
    - {m: -0.230769230769}
    - {m: -0.259259259259}
    - {m: -0.285714285714}
    - {m: -0.310344827586}
    - {m: -0.333333333333}
seeds: 10
seed: 2011
