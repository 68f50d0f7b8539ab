# BlueROV2 Heavy (Blue Robotics, 8 x T200 thrusters, ArduSub "vectored 6DOF" frame).
# Main source: von Benzon, Sorensen, Uth, Jouffroy, Liniger, Pedersen, "An Open-Source Benchmark Simulator:
# Control of a BlueROV2 Underwater Robot", J. Mar. Sci. Eng. 2022, 10(12), 1898, Table A1 and the thruster
# appendix (NED world, FRD body), read through the transcriptions ViktorNfa/bluerov2_dynamics
# fossen/BlueROV2.py and AndreasKing-Goks/0_THESIS RESULTS/Util/BlueROV2_param.m.
# Converted to body FLU: vectors (x, y, z)_FRD -> (x, -y, -z); diagonal coefficients keep their values.
# docs/vehicles.md has the table of every number, its source and the conversion.
name: bluerov2-heavy
description: >-
  BlueROV2 Heavy after von Benzon et al. 2022 (Table A1): 13.5 kg, 8 T200 thrusters limited to +-30 N
  as in the paper's simulator (the thrust its damping was identified with; thruster_limits t200-16v:
  +51.5 / -39.9 N), fresh water. About 1 N heavy as identified ("stock").
water_density: 1000.0   # kg/m^3, the paper's (fresh-water test tank)
gravity: 9.82           # m/s^2, the paper's

mass: 13.5                        # kg
inertia: [0.26, 0.23, 0.37]       # kg m^2, Ixx Iyy Izz (diagonal)
center_of_gravity: [0.0, 0.0, 0.0]
center_of_buoyancy: [0.0, 0.0, 0.01]   # FRD (0, 0, -0.01): the CoB is 1 cm above the CoG
volume: 0.0134                    # m^3 as identified: B = 131.588 N, W = 132.570 N, net -0.982 N

# The paper prints these without their minus signs (X_udot = -6.36 etc. in Fossen's convention); the
# added mass and damping below are the positive magnitudes, which is what this format stores.
added_mass: [6.36, 7.12, 18.68, 0.189, 0.135, 0.222]      # kg, kg, kg, kg m^2, kg m^2, kg m^2
linear_damping: [13.7, 0.0, 33.0, 0.0, 0.8, 0.0]          # N s/m, N m s/rad
quadratic_damping: [141.0, 217.0, 190.0, 1.19, 0.47, 1.5] # N s^2/m^2, N m s^2/rad^2

# Thrusters T1..T8 in the paper's (and ArduSub's) numbering. Positions: the paper's (0.156, 0.111, 0.085)
# and (0.12, 0.218, 0) m (FRD) mirrored into the four quadrants; the paper rotates them by the rounded
# angles 5.05, 1.91, 4.15, 1.01 rad, which misplaces them by <= 1 mm. Directions: the T200 FORWARD thrust
# direction (the stronger one), from ArduSub's vectored-6DOF motor factors; they are the negatives of the
# paper's directions (the paper's thrust model is symmetric, so its sign is arbitrary):
#   T1 front-right, T2 front-left push backwards-outwards; T3 rear-right, T4 rear-left push forwards-outwards;
#   T5..T8 (front-right, front-left, rear-right, rear-left) push down.
# Limits: +-30 N, the paper's simulator's thrusterLimit.mat (Bebel19/BlueROV2_IOC_matlab
# Parameters/thrusterLimit.mat: thrustUpperLimit 30, thrustLowerLimit -30). The paper identified the
# damping below through its own thrust model F(V) = -140.3 V^9 + 389.9 V^7 - 404.1 V^5 + 176.0 V^3 + 8.9 V
# (its Eq. 18, V in [-1, 1]), which peaks near 30.4 N: with these limits the model reaches the paper's
# Table 4 top speeds (0.72 / 0.63 / 0.71 m/s in surge / sway / heave; tests/test_thrusters.py).
# thruster_limits t200-16v: Blue Robotics T200 at 16 V, 5.25 kgf forward and 4.07 kgf reverse
# (x 9.80665 N/kgf), about 1.33x the authority the damping was identified with.
# time_constant 0.02 s: the time the paper's third-order thruster response (6136 s + 108700) /
# (s^3 + 89 s^2 + 9258 s + 108700) takes to reach 63.2 % of a step.
# The first entry is anchored (&t200) and the others merge it (<<: *t200), overriding position and direction.
thrusters:
  - &t200 {max_thrust: 30.0, min_thrust: -30.0, time_constant: 0.02,
           position: [0.156, -0.111, -0.085], direction: [-0.7071067811865475, -0.7071067811865475, 0.0]}
  - {<<: *t200, position: [0.156, 0.111, -0.085], direction: [-0.7071067811865475, 0.7071067811865475, 0.0]}
  - {<<: *t200, position: [-0.156, -0.111, -0.085], direction: [0.7071067811865475, -0.7071067811865475, 0.0]}
  - {<<: *t200, position: [-0.156, 0.111, -0.085], direction: [0.7071067811865475, 0.7071067811865475, 0.0]}
  - {<<: *t200, position: [0.12, -0.218, 0.0], direction: [0.0, 0.0, -1.0]}
  - {<<: *t200, position: [0.12, 0.218, 0.0], direction: [0.0, 0.0, -1.0]}
  - {<<: *t200, position: [-0.12, -0.218, 0.0], direction: [0.0, 0.0, -1.0]}
  - {<<: *t200, position: [-0.12, 0.218, 0.0], direction: [0.0, 0.0, -1.0]}
# Named limit sets, load("bluerov2-heavy", thruster_limits=...): "paper" is the entries above.
thruster_limits:
  paper: {max_thrust: 30.0, min_thrust: -30.0}
  t200-16v: {max_thrust: 51.4849125, min_thrust: -39.9130655}
# action_limits: not given, so the thrusters' pure-axis capacity (docs/vehicles.md): with the paper's
# limits 84.9 N surge and sway, 120 N heave, 26.2 / 14.4 / 22.7 N m roll / pitch / yaw (the paper's
# Table 4 forces: 85, 85, 120 N, 26, 14, 22 N m); with t200-16v about 112.9 N surge and sway, 159.7 N heave,
# 34.8 / 19.2 / 30.1 N m roll / pitch / yaw.

# Hull: the Heavy's outer size, length 457, width 575, height 254 mm, assumed centred on the CoG.
# Collision body: 2 (x) by 3 (y) spheres, each circumscribing a 0.2285 x 0.1917 x 0.254 m block of the box;
# a sphere surface reaches at most 0.100 m beyond the box (sideways, in y).
hull: {size: [0.457, 0.575, 0.254], center: [0.0, 0.0, 0.0]}
collision_spheres:
  - {center: [0.11425, -0.191667, 0.0], radius: 0.19588}
  - {center: [0.11425, 0.0, 0.0], radius: 0.19588}
  - {center: [0.11425, 0.191667, 0.0], radius: 0.19588}
  - {center: [-0.11425, -0.191667, 0.0], radius: 0.19588}
  - {center: [-0.11425, 0.0, 0.0], radius: 0.19588}
  - {center: [-0.11425, 0.191667, 0.0], radius: 0.19588}

# Buoyancy variants scaled from the RexROV2 experiments by the same fraction of the vehicle's mass or
# weight: negative = +100/1862.87 of the mass (5.37 %) at the CoG with the neutral volume, i.e.
# 13.5 * 100 / 1862.87 kg (net -7.117 N); positive = +250 N / 18274.8 N of the weight (1.37 %), i.e.
# 13.5 * 9.82 * 250 / (1862.87 * 9.81) N; stock = as identified (net -0.982 N).
buoyancy_variants:
  neutral: {neutral: true}
  negative: {neutral: true, payload_kg: 0.7246882498510363}
  positive: {neutral: true, extra_buoyancy_n: 1.8135674346425015}
  stock: {}
default_buoyancy: neutral

controller_model: {diagonal: true, neutral: true}
# MPPI tuning for this vehicle: its thrusters give about 4.5x the RexROV2's acceleration per unit of
# normalised action (85 N on 20 kg in surge against 2500 N on 2643 kg; 6x with t200-16v), so the
# RexROV2's noise of 0.25 shakes it that much harder; 0.1 keeps the closed-loop jitter and steady error small
# (docs/results.md, BlueROV2 Heavy).
mppi: {noise_std: 0.1}

# What ArduSub does with a MANUAL_CONTROL message (warp-mppi-mavlink; docs/ardusub.md gives the ArduSub
# source line of each number): FRAME_CONFIG 2 (AP_Motors6DOF SUB_FRAME_VECTORED_6DOF factors, motors
# numbered as the thrusters above), JS_GAIN_DEFAULT 0.5 and JS_THR_GAIN 1.0 (ArduSub/Parameters.cpp
# defaults; set them to the vehicle's), ACRO_YAW_P / 4.5 = 1, MOT_1..8_DIRECTION 1, and the T200 thrust
# (N) -> PWM (us) fit of Robotic-Decision-Making-Lab/auv_controllers, used from where it turns back
# (-39.95 N) to 60 N.
ardusub:
  frame: vectored_6dof
  pilot_gain: 0.5
  throttle_gain: 1.0
  yaw_scale: 1.0
  motor_direction: [1, 1, 1, 1, 1, 1, 1, 1]
  thrust_to_pwm: [1498.0, 12.01, -0.04731, -0.002098, 2.251e-5]
  thrust_range: [-39.95, 60.0]
