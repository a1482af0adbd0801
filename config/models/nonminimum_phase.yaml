# A non-minimum-phase example: y = x1 has relative degree 2 and the internal state x3 obeys
# x3' = x3 + x1^2 + x2, so the zero dynamics (z = 0) is eta' = eta: unstable, non-minimum phase.
name: nonminimum_phase
description: relative degree 2 with unstable zero dynamics eta' = eta
states: [x1, x2, x3]
inputs: [u]
f: ["x2", "-x1 + sin(x3)", "x3 + x1**2 + x2"]
g: [0, 1, 0]
h: [x1]
outputs: [y]
