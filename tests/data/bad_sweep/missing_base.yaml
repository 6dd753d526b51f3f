# expect: base: Field required
grid: {noise.sigma: [1.0e-5]}
