noise:
  sigma: -1.0e-5
