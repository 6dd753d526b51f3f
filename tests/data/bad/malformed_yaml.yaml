plant:
  m: [1, 2
