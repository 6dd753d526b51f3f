# expect: seeds: seed 3 appears twice
base: ../../../configs/paper.yaml
seeds: [3, 4, 3]
