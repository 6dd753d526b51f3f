# expect: seed: the root seed only applies to a count
base: ../../../configs/paper.yaml
seeds: [1, 2]
seed: 7
