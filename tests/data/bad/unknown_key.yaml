plant:
  mass: 1.0e-7
