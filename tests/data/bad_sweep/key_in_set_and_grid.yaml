# expect: grid.noise.sigma: also under set
base: ../../../configs/paper.yaml
set: {noise.sigma: 1.0e-5}
grid: {noise.sigma: [2.0e-5]}
