"""warp_mppi: model predictive path integral control for underwater vehicles on NVIDIA Warp.

Layout (each module imports only from those above it in this list)::

    checks, state       input checks and physical ranges; the 13-vector state and attitude helpers (NumPy)
    frames              ENU/FLU <-> NED/FRD conversions shared by the vehicle links (NumPy)
    files               atomic, exclusive output files, output claims, strict JSON, signal handling
    vehicles            Vehicle type, YAML loader and validation, built-in vehicle files
    kernels             all Warp code: dynamics, costs, rollout, reductions, plant
    devices, model      Warp device selection; the vehicle packed for the kernels, NumPy model API
    obstacles           shapes: validation, kernel packing, distance, drawing
    reference           paths and trajectories: validation, the polyline the kernels follow, NumPy tracking
    sim                 the batched plant simulator
    control             the Controller protocol, MPPI (one or E environments), PID baselines
    record              Rerun recordings (uses only the Controller protocol)
    experiments         scenarios, runner (single and batched), metrics, result files, the scripts'
                        harness, studies as Ray tasks (Ray imported only when asked for)
    identify            least-squares identification of damping, added mass and buoyancy from logs (NumPy)
    cli                 the ``warp-mppi`` command
    ros, mavlink        vehicle links: ROS 2 nodes (rclpy), the ArduSub bridge (pymavlink); optional extras
"""

from .vehicles import Vehicle, load, rexrov2

__all__ = ["Vehicle", "load", "rexrov2"]
__version__ = "0.2.0"
