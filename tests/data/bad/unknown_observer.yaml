observer:
  kind: particle_filter
