# expect: grdi: Extra inputs are not permitted
base: ../../../configs/paper.yaml
grdi: {noise.sigma: [1.0e-5]}
