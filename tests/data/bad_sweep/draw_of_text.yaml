# expect: random.rate.kind: the scenario's value paper is not a number
base: ../../../configs/paper.yaml
random: {rate.kind: {dist: uniform, rel_range: 0.1}}
