# expect: noise.sigma: Input should be greater than or equal to 0
base: ../../../configs/paper.yaml
grid: {noise.sigma: [1.0e-5, -1.0e-5]}
