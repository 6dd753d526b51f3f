# Monte Carlo of the paper's case (Chi & Chen 2011, section 5): the paper reports one noise
# realisation; this runs 20, each with its own noise stream derived from the root seed.
#   gyro sweep configs/sweep_paper_mc.yaml -o runs/paper_mc
name: paper_mc
description: The paper's demonstration case over 20 noise seeds.
base: paper.yaml
seeds: 20
seed: 2011
