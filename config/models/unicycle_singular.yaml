# The kinematic unicycle (42) with y = (x1, x2): G = [[cos x3, 0], [sin x3, 0]] is singular
# everywhere. `dynamic_extension: auto` finds one integrator on u1 (the lecture's xi = u1, (45)-(46));
# the extended system has relative degree (2, 2) and det G = u1 (singular at xi = 0).
name: unicycle
description: kinematic unicycle, position output; static feedback fails, dynamic extension works
states: [x1, x2, x3]     # [m], [m], [rad] heading
inputs: [u1, u2]         # [m/s] forward speed, [rad/s] turn rate
f: [0, 0, 0]
g:
  u1: ["cos(x3)", "sin(x3)", 0]
  u2: [0, 0, 1]
h: [x1, x2]
outputs: [px, py]
dynamic_extension: auto
