# expect: grid.noise.sigma: Input should be a valid list
base: ../../../configs/paper.yaml
grid: {noise.sigma: 1.0e-5}
