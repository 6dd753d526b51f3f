# expect: set: simulation.duration: Input should be greater than 0
base: ../../../configs/paper.yaml
set: {simulation.duration: -1}
