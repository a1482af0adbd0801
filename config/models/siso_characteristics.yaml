# A single-input model whose internal coordinate needs the PDE L_g eta = d eta/dx2 + x3 d eta/dx3 = 0:
# its characteristics dx3/dx2 = x3 give eta = x3 exp(−x2), in none of the candidate families. y = x1
# has relative degree 2; Phi = (x1, x2, x3 exp(−x2)) with inverse x3 = eta exp(z2); the zero dynamics
# are eta' = −eta (minimum phase).
name: siso_characteristics
description: SISO, relative degree 2, eta = x3 exp(-x2) from the characteristics of g
states: [x1, x2, x3]
inputs: [u]
f: [x2, "-sin(x1)", "x1 - x3"]
g: [0, 1, x3]
h: [x1]
outputs: [y]
