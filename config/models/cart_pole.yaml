# The lecture's Example 2 cart-pole, (38)-(39) as corrected by THEORY.md errata 1, with the
# collocated output y = x (the cart). q = (x, th): th from the upright, point mass m_p at l.
# M = [[m_c + m_p, m_p l cos th], [m_p l cos th, m_p l^2]], h = (-m_p l dth^2 sin th, 0),
# phi = (0, -m_p l g sin th); q'' = M^-1 ((F, 0) - h - phi). The internal state is the pole angle
# and its momentum (found by the candidate search); at the upright the zero dynamics is the
# inverted pendulum th'' = (g/l) th: non-minimum phase. Parameters of plants/cart_pole.py.
name: cart_pole
description: cart-pole (Example 2, errata 1), collocated output x; upright is non-minimum phase
states: [x, th, dx, dth]        # [m, rad, m/s, rad/s]
inputs: [F]                     # cart force [N]
parameters:
  m_c: 1.0      # [kg] cart
  m_p: 0.5      # [kg] pole tip
  l: 0.5        # [m]
  g: 9.81       # [m/s^2]
definitions:
  m11: "m_c + m_p"
  m12: "m_p*l*cos(th)"
  m22: "m_p*l**2"
  b1: "-m_p*l*dth**2*sin(th)"
  b2: "-m_p*l*g*sin(th)"
  detM: "m11*m22 - m12**2"
f: [dx, dth, "(-m22*b1 + m12*b2)/detM", "(m12*b1 - m11*b2)/detM"]
g: [0, 0, "m22/detM", "-m12/detM"]
h: [x]
outputs: [x]
equilibrium: [0, 0, 0, 0]
