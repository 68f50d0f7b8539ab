"""MAVLink bridge from the MPPI controller to ArduSub (optional extra ``mavlink``: pymavlink).

pymavlink is imported only in this package (:mod:`warp_mppi.mavlink.bridge`); :mod:`.ardusub` is the
NumPy model of ArduSub's command path that the bridge inverts and the tests' emulator runs. The
command is ``warp-mppi-mavlink`` (:mod:`.cli`); docs/ardusub.md has the parameters, frames and
calibration.
"""
