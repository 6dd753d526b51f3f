# expect: plant.kxxx: Extra inputs are not permitted
base: ../../../configs/paper.yaml
grid: {plant.kxxx: [60.0, 70.0]}
