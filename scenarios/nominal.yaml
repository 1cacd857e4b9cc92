# No faults: every residual is zero to rounding, every estimate within 0.01 pp of zero.
name: nominal
faults: {}
