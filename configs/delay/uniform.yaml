# Uniform random delays on {low, ..., high}; Δmax = high (the paper's Table 1 setting).
name: uniform${.low}-${.high}
kind: uniform
low: 0
high: 5
