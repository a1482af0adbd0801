# The planar UAV (48)-(50): m [x1'', x2''] = R(x3) [0, u1] + [0, -m g], J x3'' = u2, with
# y = (x1, x2). G is singular everywhere (u2 does not reach y''); two integrators on u1 (the
# lecture's xi = (u1, u1'), (56)) give relative degree (4, 4) and det G proportional to u1.
name: planar_uav
description: planar quadrotor, position output, dynamic extension with two integrators on u1
states: [x1, x2, x3, x4, x5, x6]    # y [m], z [m], roll [rad], and their rates
inputs: [u1, u2]                    # thrust [N], torque [N m]
parameters:
  m: 1.0      # [kg]
  J: 0.01     # [kg m^2]
  g0: 9.81    # [m/s^2]
f: [x4, x5, x6, 0, -g0, 0]
g:
  u1: [0, 0, 0, "-sin(x3)/m", "cos(x3)/m", 0]
  u2: [0, 0, 0, 0, 0, "1/J"]
h: [x1, x2]
outputs: [py, pz]
equilibrium: [0, 0, 0, 0, 0, 0]
dynamic_extension: {u1: 2}
