# expect: seeds: a count must be at least 1
base: ../../../configs/paper.yaml
seeds: 0
