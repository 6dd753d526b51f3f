# expect: set.seed:
base: ../../../configs/paper.yaml
set: {seed: 3}
