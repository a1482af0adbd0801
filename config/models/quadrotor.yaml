# The quadrotor in 3-D (fblin_ros.plants.quadrotor, (Q48)-(Q50)) with a diagonal inertia:
# p'' = (u1/m) R(q) e3 - g e3,  q' = q ⊗ (w, 0)/2,  J w' = tau - w × J w, outputs (x, y, z, yaw).
# The decoupling matrix is singular everywhere (u1 reaches p'' but the moments only p''''); two
# integrators on the thrust (the compensator xi = (u1, u1'): dynamic_extension below, or
# --extend u1=2) give the relative degrees (4, 4, 4, 2) and the law of fblin_ros.laws.quadrotor
# (tested numerically). `fblin derive` takes a few seconds on this model.
# One internal coordinate (13 + 2 states, 14 linearized): the search picks eta = qw, regular at hover
# (qx is not: at hover its gradient repeats the y-chain's y'' = -2 u1 qw qx / m). On y = y* the zero
# dynamics are qw' = 0, the quaternion's norm conserved: stable, not asymptotically.
name: quadrotor
description: quadrotor, position and heading outputs, unit quaternion attitude, body moments
states: [px, py, pz, vx, vy, vz, qx, qy, qz, qw, wx, wy, wz]   # m, m/s, quaternion, rad/s (body)
inputs: [u1, tx, ty, tz]            # thrust [N] along body z, body moments [N m]
parameters:
  m: 1.0      # [kg]
  Jx: 0.01    # [kg m^2]
  Jy: 0.012
  Jz: 0.02
  g0: 9.81    # [m/s^2]
f: [vx, vy, vz, 0, 0, -g0,
    "(qw*wx + qy*wz - qz*wy)/2", "(qw*wy + qz*wx - qx*wz)/2", "(qw*wz + qx*wy - qy*wx)/2",
    "-(qx*wx + qy*wy + qz*wz)/2",
    "-(Jz - Jy)*wy*wz/Jx", "-(Jx - Jz)*wz*wx/Jy", "-(Jy - Jx)*wx*wy/Jz"]
g:
  u1: [0, 0, 0, "2*(qx*qz + qy*qw)/m", "2*(qy*qz - qx*qw)/m", "(1 - 2*(qx**2 + qy**2))/m",
       0, 0, 0, 0, 0, 0, 0]
  tx: [0, 0, 0, 0, 0, 0, 0, 0, 0, 0, "1/Jx", 0, 0]
  ty: [0, 0, 0, 0, 0, 0, 0, 0, 0, 0, 0, "1/Jy", 0]
  tz: [0, 0, 0, 0, 0, 0, 0, 0, 0, 0, 0, 0, "1/Jz"]
h: [px, py, pz, "atan2(2*(qx*qy + qz*qw), 1 - 2*(qy**2 + qz**2))"]
outputs: [x, y, z, yaw]
equilibrium: [0, 0, 1, 0, 0, 0, 0, 0, 0, 1, 0, 0, 0]
dynamic_extension: {u1: 2}
