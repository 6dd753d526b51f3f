# expect: random.plant.kxx: Input tag 'gauss'
base: ../../../configs/paper.yaml
random: {plant.kxx: {dist: gauss, rel_std: 0.05}}
