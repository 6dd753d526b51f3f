plant:
  dxx: -1.0e-6
