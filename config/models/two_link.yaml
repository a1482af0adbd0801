# The lecture's Example 1 two-link robot (36)-(37) as ẋ = f(x) + g(x) u with x = (q, q̇):
# q̈ = M(q)⁻¹ (u − h − φ). With y = q the derivation gives γ = (2, 2), G = M⁻¹ and the law
# u = M v + h + φ — computed torque (7). Angles from the horizontal (errata 7); the parameter values
# are those of fblin_ros.plants.two_link.TwoLinkParams / config/robots/two_link.urdf.
name: two_link
description: two-link robot of Example 1, joint-angle outputs (computed torque)
states: [q1, q2, dq1, dq2]      # [rad, rad, rad/s, rad/s]
inputs: [u1, u2]                # joint torques [N m]
parameters:
  m1: 1.0        # [kg]
  m2: 1.0        # [kg]
  l1: 1.0        # [m]
  lc1: 0.5       # [m]
  lc2: 0.5       # [m]
  I1: 0.0833333333333333   # [kg m^2] (1/12)
  I2: 0.0833333333333333   # [kg m^2]
  g: 9.81        # [m/s^2]
definitions:
  m11: "m1*lc1**2 + m2*(l1**2 + lc2**2 + 2*l1*lc2*cos(q2)) + I1 + I2"
  m12: "m2*(lc2**2 + l1*lc2*cos(q2)) + I2"
  m22: "m2*lc2**2 + I2"
  a: "m2*l1*lc2*sin(q2)"
  h1: "-a*dq2**2 - 2*a*dq2*dq1"
  h2: "a*dq1**2"
  phi1: "(m1*lc1 + m2*l1)*g*cos(q1) + m2*lc2*g*cos(q1 + q2)"
  phi2: "m2*lc2*g*cos(q1 + q2)"
  detM: "m11*m22 - m12**2"
f: [dq1, dq2, "(-m22*(h1 + phi1) + m12*(h2 + phi2))/detM", "(m12*(h1 + phi1) - m11*(h2 + phi2))/detM"]
g:
  u1: [0, 0, "m22/detM", "-m12/detM"]
  u2: [0, 0, "-m12/detM", "m11/detM"]
h: [q1, q2]
outputs: [q1, q2]
