"""Warp kernels and functions of warp_mppi (no Python-side state)."""
