# expect: random.plant.kxxx: not a key of the scenario
base: ../../../configs/paper.yaml
random: {plant.kxxx: {dist: normal, rel_std: 0.05}}
