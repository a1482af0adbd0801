# The planar UAV (48)-(50) with the lecture's compensator xi = (u1, u1') added as states x7, x8
# (x7 = thrust u1 [N], x8 = its rate [N/s]); the new inputs are a = u1'' [N/s^2] and the torque u2.
# y = (x1, x2) then has relative degree (4, 4) and the derived law is (56) (errata 6).
name: planar_uav_compensator
description: planar quadrotor with xi = (u1, u1') as states (dynamic feedback as static feedback)
states: [x1, x2, x3, x4, x5, x6, xi1, xi2]
inputs: [a, u2]
parameters:
  m: 1.0      # [kg]
  J: 0.01     # [kg m^2]
  g0: 9.81    # [m/s^2]
f: [x4, x5, x6, "-sin(x3)*xi1/m", "cos(x3)*xi1/m - g0", 0, xi2, 0]
g:
  a: [0, 0, 0, 0, 0, 0, 0, 1]
  u2: [0, 0, 0, 0, 0, "1/J", 0, 0]
h: [x1, x2]
outputs: [py, pz]
equilibrium: {xi1: "m*g0"}
