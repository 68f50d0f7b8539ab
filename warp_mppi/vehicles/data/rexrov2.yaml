# RexROV2 work-class ROV as simulated by UUV Simulator (Gazebo) and used by Nicolay et al., "Enhancing
# AUV Autonomy With Model Predictive Path Integral Control". Body FLU (x forward, y left, z up), SI units.
# Sources: uuvsimulator/rexrov2 @ 1546681 (rexrov2_description/urdf/rexrov2_base.xacro, rexrov2.gazebo.xacro,
# rexrov2_actuators.xacro; rexrov2_control/config/thruster_manager.yaml) and the paper's prediction model
# (NicolayP/mppi-rexrov2 @ 60761ab, config/models/rexrov2.diag.yaml, src/models/auv_model.py).
# The format is documented in docs/vehicles.md.
name: rexrov2
description: >-
  RexROV2 (UUV Simulator): 1862.87 kg, 6 thrusters of +-1540 N. Plant = full added mass (converted
  FRD -> FLU) and full inertia; controller = the paper's diagonal model.
water_density: 1028.0            # kg/m^3, UUV Simulator fluid_density (rexrov2.gazebo.xacro)
gravity: 9.81                    # m/s^2, the paper's prediction model (mppi-rexrov2 src/models/auv_model.py)

mass: 1862.87                    # kg (rexrov2_base.xacro, Berg2012 p.28)
# Inertia about the CoG (kg m^2); the URDF products of inertia used as they are as off-diagonals.
inertia:
  - [525.39, 1.44, 33.41]
  - [1.44, 794.2, 2.6]
  - [33.41, 2.6, 691.23]
center_of_gravity: [0.0, 0.0, 0.0]
center_of_buoyancy: [0.0, 0.0, 0.3]   # rexrov2.gazebo.xacro (replaces Berg2012's NWU value)
volume: 1.83826                  # m^3 as identified (Berg2012 p.31): net +263.5 N. See buoyancy_variants.

# Added mass (Berg2012 p.28, rexrov2.gazebo.xacro), given for Gazebo's body FRD frame and converted here to FLU:
# M_A,FLU = T M_A,FRD T with T = diag(1, -1, -1, 1, -1, -1). The (w, r) / (r, w) asymmetry 10.774 / 10.775
# of the source is kept as given.
added_mass:
  - [779.79, 6.8773, 103.32, 8.5426, 165.54, 7.8033]
  - [6.8773, 1222.0, 51.29, -409.44, -5.8488, 62.726]
  - [103.32, 51.29, 3659.9, -6.1112, -386.42, 10.774]
  - [8.5426, -409.44, -6.1112, 534.9, 10.027, -21.019]
  - [165.54, -5.8488, -386.42, 10.027, 842.69, -1.1162]
  - [7.8033, 62.726, 10.775, -21.019, -1.1162, 224.32]
# Damping (rexrov2.gazebo.xacro; the source stores them negative, here positive = dissipation). Diagonal.
linear_damping: [74.82, 69.48, 728.4, 268.8, 309.77, 105.0]          # N/(m/s), N m/(rad/s)
quadratic_damping: [748.22, 992.53, 1821.01, 672.0, 774.44, 523.27]  # N/(m/s)^2, N m/(rad/s)^2

# Thrusters (rexrov2_actuators.xacro, thruster_manager.yaml): thrust along +x of each thruster frame; the frames relative to base_link are
#   id  position (x, y, z) m         rpy (deg)
#   0   ( 0.4878,  0.0,    0.2373)   (0,   0,   90)
#   1   (-0.8217,  0.0,    0.589 )   (0, -75,    0)
#   2   ( 0.8654, -0.5322, 0.5332)   (0, -67.5, 90)
#   3   ( 0.8654,  0.5322, 0.5332)   (0,  67.5, 90)
#   4   (-0.7076,  0.5129, 0.2404)   (0,   0,   25)
#   5   (-0.7076, -0.5129, 0.2404)   (0,   0,  -25)
# direction = Rz(yaw) Ry(pitch) Rx(roll) (1, 0, 0), written with full float64 precision. Limits +-1540 N
# (UUV thruster manager, clipped per thruster), first-order lag 0.05 s (Gazebo thruster plugin).
thrusters:
  - {position: [0.4878, 0.0, 0.2373], direction: [6.123233995736766e-17, 1.0, 0.0],
     max_thrust: 1540.0, min_thrust: -1540.0, time_constant: 0.05}
  - {position: [-0.8217, 0.0, 0.589], direction: [0.25881904510252074, 0.0, 0.9659258262890683],
     max_thrust: 1540.0, min_thrust: -1540.0, time_constant: 0.05}
  - {position: [0.8654, -0.5322, 0.5332], direction: [2.3432602026631496e-17, 0.38268343236508984, 0.9238795325112867],
     max_thrust: 1540.0, min_thrust: -1540.0, time_constant: 0.05}
  - {position: [0.8654, 0.5322, 0.5332], direction: [2.3432602026631496e-17, 0.38268343236508984, -0.9238795325112867],
     max_thrust: 1540.0, min_thrust: -1540.0, time_constant: 0.05}
  - {position: [-0.7076, 0.5129, 0.2404], direction: [0.9063077870366499, 0.42261826174069944, 0.0],
     max_thrust: 1540.0, min_thrust: -1540.0, time_constant: 0.05}
  - {position: [-0.7076, -0.5129, 0.2404], direction: [0.9063077870366499, -0.42261826174069944, 0.0],
     max_thrust: 1540.0, min_thrust: -1540.0, time_constant: 0.05}
# The paper's MPPI action bounds (rexrov2.diag.yaml limMax); larger than the thrusters'
# pure-axis capacity in sway (1600 N).
action_limits: [2500.0, 2500.0, 2500.0, 1500.0, 1500.0, 1500.0]

# Hull: the buoyancy bounding box of rexrov2.gazebo.xacro, length 2.6, width 1.5, height 1.6 m, centred on
# base_link (the collision plates span z = -0.8 .. +0.8). Collision body: one sphere per octant of the box,
# each circumscribing its 1.3 x 0.75 x 0.8 m octant (radius sqrt(0.65^2 + 0.375^2 + 0.4^2) = 0.85037,
# rounded up). A sphere surface reaches at most 0.475 m beyond the box (sideways, in y).
hull: {size: [2.6, 1.5, 1.6], center: [0.0, 0.0, 0.0]}
collision_spheres:
  - {center: [0.65, 0.375, 0.4], radius: 0.8504}
  - {center: [0.65, 0.375, -0.4], radius: 0.8504}
  - {center: [0.65, -0.375, 0.4], radius: 0.8504}
  - {center: [0.65, -0.375, -0.4], radius: 0.8504}
  - {center: [-0.65, 0.375, 0.4], radius: 0.8504}
  - {center: [-0.65, 0.375, -0.4], radius: 0.8504}
  - {center: [-0.65, -0.375, 0.4], radius: 0.8504}
  - {center: [-0.65, -0.375, -0.4], radius: 0.8504}

# The paper's buoyancy experiments (the paper's text; its buoyancy modes are in none of the authors' repositories): neutral V = m / rho; negative = +100 kg at the CoG with
# the neutral volume (net -981 N); positive = net +250 N; stock = the identified volume (net +263.5 N).
buoyancy_variants:
  neutral: {neutral: true}
  negative: {neutral: true, payload_kg: 100.0}
  positive: {neutral: true, extra_buoyancy_n: 250.0}
  stock: {}
default_buoyancy: neutral

# The paper's prediction model: diagonal added mass and inertia (rexrov2.diag.yaml). Its volume is the
# neutral one through default_buoyancy, not forced: rexrov2("controller", "negative") carries the ballast.
controller_model: {diagonal: true, neutral: false}
