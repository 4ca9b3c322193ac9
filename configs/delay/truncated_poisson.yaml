# The paper's Section 4.2 process: Poisson(rate) truncated to {0, ..., max_delay}.
name: poisson${.rate}-max${.max_delay}
kind: truncated_poisson
rate: 3.0
max_delay: 10
