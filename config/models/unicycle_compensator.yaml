# The unicycle with the compensator state xi = u1 added as a state (lecture (45)-(46)); the new input
# a = u1' enters xi' = a. Relative degree (2, 2), G = [[cos x3, -xi sin x3], [sin x3, xi cos x3]],
# det G = xi; the law is xi' = v1 cos x3 + v2 sin x3, u2 = (v2 cos x3 - v1 sin x3)/xi.
name: unicycle_compensator
description: unicycle with xi = u1 as a state (dynamic feedback written as static feedback)
states: [x1, x2, x3, xi]
inputs: [a, u2]
f: ["xi*cos(x3)", "xi*sin(x3)", 0, 0]
g:
  a: [0, 0, 0, 1]
  u2: [0, 0, 1, 0]
h: [x1, x2]
outputs: [px, py]
equilibrium: [0, 0, 0, 1]
