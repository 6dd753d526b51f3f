# expect: base:
base: no_such_scenario.yaml
