# expect: random.plant.kxx: give exactly one of std and rel_std
base: ../../../configs/paper.yaml
random: {plant.kxx: {dist: normal, std: 1.0, rel_std: 0.05}}
