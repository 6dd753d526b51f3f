# expect: malformed YAML
base: [../../../configs/paper.yaml
