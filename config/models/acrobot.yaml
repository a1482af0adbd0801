# The acrobot (lecture Example 1 with u1 = 0: joint 1 passive, joint 2 actuated) with the collocated
# output y = q2 (THEORY.md 1, (11)-(24)). Relative degree 2; the internal coordinates are the passive
# angle q1 and its generalized momentum p1 = m11 dq1 + m12 dq2 (L_g p1 = (M M^-1)_12 = 0), given here
# to show the check (the candidate search finds it too, as a momentum g_b x_a - g_a x_b). At the
# upright x* = (pi/2, 0, 0, 0) the zero dynamics is the locked pendulum balanced upright: a saddle,
# non-minimum phase.
name: acrobot
description: acrobot, collocated output q2, internal state (q1, p1); upright is non-minimum phase
states: [q1, q2, dq1, dq2]      # [rad, rad, rad/s, rad/s], angles from the horizontal
inputs: [u2]                    # torque at joint 2 [N m]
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
g: [0, 0, "-m12/detM", "m11/detM"]
h: [q2]
outputs: [q2]
equilibrium: [1.5707963267948966, 0, 0, 0]
eta: [q1, "m11*dq1 + m12*dq2"]
