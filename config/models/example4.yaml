# Lecture Example 4 (section 3.3): y = x1 has relative degree 2; eta = x2 + x3 gives the zero
# dynamics eta' = -eta (minimum phase). eta is searched for automatically; uncomment to check it.
name: example4
description: three-state system with one internal coordinate (lecture Example 4)
states: [x1, x2, x3]
inputs: [u]
f: ["x3 - x2**3", "-x2", "x1**2 - x3"]
g: [0, -1, 1]
h: [x1]
outputs: [y]
equilibrium: [0, 0, 0]
# eta: ["x2 + x3"]
