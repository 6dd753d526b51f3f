observer:
  initial_error: {m: 0.2, spring: 0.1}
