# expect: grid.noise.sigma: List should have at least 1 item
base: ../../../configs/paper.yaml
grid: {noise.sigma: []}
