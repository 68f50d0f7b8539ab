"""Model evaluations per second of the Warp Fossen model (derivative and RK2 step kernels).

Usage: python benchmarks/model_throughput.py [--device cpu|cuda:0] [--repeats 20]
"""

import argparse
import time

import numpy as np
import warp as wp

from warp_mppi import rexrov2
from warp_mppi.devices import quiet_warp, resolve_device
from warp_mppi.kernels import dynamics
from warp_mppi.model import pack_vehicle


def main():
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--device", default="cpu")
    ap.add_argument("--repeats", type=int, default=20)
    ap.add_argument("-v", "--verbose", action="store_true", help="show Warp's own messages (banner, compilation)")
    args = ap.parse_args()
    quiet_warp(verbose=args.verbose)
    dev = resolve_device(args.device)
    model = pack_vehicle(rexrov2("plant", "stock"))
    rng = np.random.default_rng(0)
    print(f"device: {dev} ({dev.name})")
    print("| N | kernel | median ms | evaluations/s |")
    print("|---:|---|---:|---:|")
    for n in (1_000, 10_000, 100_000):
        x = np.zeros((n, 13), np.float32)
        x[:, 2] = -50
        x[:, 6] = 1
        x[:, 7:] = rng.uniform(-1, 1, (n, 6))
        xs = wp.array(x, dtype=dynamics.vec13, device=dev)
        us = wp.array(rng.uniform(-1000, 1000, (n, 6)).astype(np.float32), dtype=wp.spatial_vector, device=dev)
        cs = wp.zeros(n, dtype=wp.vec3, device=dev)  # no current
        ds = wp.zeros(n, dtype=wp.spatial_vector, device=dev)  # no disturbance
        out = wp.empty(n, dtype=dynamics.vec13, device=dev)
        for name, kernel, extra, evals in (
            ("derivative", dynamics.derivative_kernel, [], 1),
            ("rk2 step", dynamics.step_kernel, [0.1, int(dynamics.RK2)], 2),
        ):
            times = []
            for _ in range(args.repeats + 1):
                wp.synchronize_device(dev)
                t0 = time.perf_counter()
                wp.launch(kernel, dim=n, inputs=[model, xs, us, cs, ds, *extra], outputs=[out], device=dev)
                wp.synchronize_device(dev)
                times.append(time.perf_counter() - t0)
            med = float(np.median(times[1:]))
            print(f"| {n:,} | {name} | {med * 1e3:.3f} | {n * evals / med:.3e} |")


if __name__ == "__main__":
    main()
