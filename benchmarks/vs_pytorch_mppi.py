"""warp_mppi against pytorch_mppi on the same RexROV2 control step, in one run.

Times a full ``MPPIController.command()`` (rollouts, reduction, update, smoothing, command to the host)
and ``pytorch_mppi.MPPI.command()`` with the same controller model (diagonal RexROV2, RK2, dt 0.1 s)
written in torch below, the same stage/terminal costs, K samples and horizon T. On the CPU both
rollout drivers are timed: "lanes" (the default, 16 samples per thread in SIMD lanes) and "scalar"
(one sample per thread, the CUDA kernel). The implementations of a row group are timed round-robin,
one call each in turn, so that a shared machine's load falls on all of them alike; pytorch_mppi is
timed after them: a warp_mppi call right after a pytorch_mppi call took 6.9 ms instead of 3.7 ms
(K=2000, T=25, 2-core VM). Ratios are of medians. Then sweeps K, T and the CPU thread count for
warp_mppi. Needs the ``bench`` extra (torch, pytorch-mppi) for the comparison rows.

Usage: python benchmarks/vs_pytorch_mppi.py [--device cpu|cuda:0] [--repeats 30]
       [--samples 500 1000 2000 4000 8000 16384 65536] [--horizons 10 25 50] [--threads 1 2]
       [--cpu-rollouts lanes scalar] [--torch-max-samples 8000] [--json PATH]
"""

from __future__ import annotations

import argparse
import json
import os
import pathlib
import platform
import time

import numpy as np

from warp_mppi import files, rexrov2
from warp_mppi.devices import quiet_warp
from warp_mppi.control import MPPIConfig, MPPIController
from warp_mppi.control.mppi import default_state_weights, default_terminal_weights
from warp_mppi.state import make_goal

GOAL = make_goal([10.0, 0.0, -50.0])
STATE = make_goal([0.0, 0.0, -50.0])
STATE[7] = 0.3


def torch_model(torch, device):
    """Batched controller model (diagonal RexROV2, as kernels/dynamics.py) and costs, in torch float32."""
    v = rexrov2("controller")
    f = dict(device=device, dtype=torch.float32)
    m_rb = torch.tensor(np.diag(v.mass_rigid_body), **f)
    m_a = torch.tensor(np.diag(v.added_mass), **f)
    m_inv = 1.0 / (m_rb + m_a)
    d_lin = torch.tensor(np.diag(v.damping_linear), **f)  # the diagonal damping of a (6, 6) matrix
    d_quad = torch.tensor(np.diag(v.damping_quadratic), **f)
    r_b = torch.tensor(v.r_b, **f)
    buoy, net = float(v.buoyancy_force), float(v.net_buoyancy)
    limits = torch.tensor(v.action_limits, **f)
    cfg = MPPIConfig()
    q = torch.tensor(default_state_weights(cfg, v), **f)
    qt = torch.tensor(default_terminal_weights(cfg, v), **f)
    goal = torch.tensor(GOAL, **f)

    def deriv(x, tau):
        quat = x[:, 3:7] / x[:, 3:7].norm(dim=1, keepdim=True)
        qx, qy, qz, qw = quat.unbind(1)
        v_lin, w = x[:, 7:10], x[:, 10:13]
        nu = x[:, 7:13]
        a = (m_rb + m_a) * nu
        c_lin = torch.cross(w, a[:, :3], dim=1)
        c_ang = torch.cross(v_lin, a[:, :3], dim=1) + torch.cross(w, a[:, 3:], dim=1)
        damp = (d_lin + d_quad * nu.abs()) * nu
        up = torch.stack([2 * (qx * qz - qy * qw), 2 * (qy * qz + qx * qw), 1 - 2 * (qx * qx + qy * qy)], 1)
        restoring = torch.cat([net * up, torch.cross(buoy * r_b.expand_as(up), up, dim=1)], 1)
        nu_dot = m_inv * (tau - torch.cat([c_lin, c_ang], 1) - damp + restoring)
        # p_dot = R(q) v
        t = 2 * torch.cross(quat[:, :3], v_lin, dim=1)
        p_dot = v_lin + qw[:, None] * t + torch.cross(quat[:, :3], t, dim=1)
        wx, wy, wz = w.unbind(1)
        q_dot = 0.5 * torch.stack(
            [qw * wx + qy * wz - qz * wy, qw * wy + qz * wx - qx * wz, qw * wz + qx * wy - qy * wx,
             -qx * wx - qy * wy - qz * wz], 1)  # fmt: skip
        return torch.cat([p_dot, q_dot, nu_dot], 1)

    def dynamics(x, u):
        tau = u.clamp(-1.0, 1.0) * limits
        k1 = deriv(x, tau)
        k2 = deriv(x + 0.1 * k1, tau)
        y = x + 0.05 * (k1 + k2)
        return torch.cat([y[:, :3], y[:, 3:7] / y[:, 3:7].norm(dim=1, keepdim=True), y[:, 7:]], 1)

    def weighted(x, w):
        e_p = x[..., :3] - goal[:3]
        d = (x[..., 3:7] * goal[3:7]).sum(-1).abs().clamp(max=1.0)
        theta = 2 * torch.acos(d)
        e_v = x[..., 7:] - goal[7:]
        return (w[:3] * e_p**2).sum(-1) + w[3] * theta**2 + (w[4:] * e_v**2).sum(-1)

    def running_cost(x, u):
        return weighted(x, q)

    def terminal_cost(states, actions):
        return weighted(states[..., -1, :], qt)

    return dynamics, running_cost, terminal_cost


def time_calls(fn, repeats: int, sync) -> np.ndarray:
    return time_round_robin([(fn, sync)], repeats)[0]


def command_cost_parser(description: str, repeats: int, *, cpu_rollout: bool = False,
                        verbose: bool = False) -> argparse.ArgumentParser:
    """The options of the scripts that time one command of several configurations (the
    ``*_cost.py`` and ``thruster_space.py`` benchmarks): --device, --cpu-rollout (with
    ``cpu_rollout``), --samples, --horizon, --repeats (default ``repeats``) and -v (with ``verbose``)."""
    ap = argparse.ArgumentParser(description=description)
    ap.add_argument("--device", default="cpu")
    if cpu_rollout:
        ap.add_argument("--cpu-rollout", default="lanes", choices=("lanes", "scalar"))
    ap.add_argument("--samples", type=int, default=2000)
    ap.add_argument("--horizon", type=int, default=25)
    ap.add_argument("--repeats", type=int, default=repeats)
    if verbose:
        ap.add_argument("-v", "--verbose", action="store_true", help="show Warp's own messages (banner, compilation)")
    return ap


def time_round_robin(calls, repeats: int) -> list[np.ndarray]:
    """ms per call of each (fn, sync) in ``calls``, timed in turn: fn 1, fn 2, ..., fn 1, ..."""
    for fn, sync in calls:
        for _ in range(3):
            fn()
        sync()
    out = np.empty((len(calls), repeats))
    for i in range(repeats):
        for j, (fn, sync) in enumerate(calls):
            t0 = time.perf_counter()
            fn()
            sync()
            out[j, i] = time.perf_counter() - t0
    return list(out * 1e3)


def no_sync():
    pass


def warp_call(device: str, k: int, t: int, cpu_rollout: str = "lanes", threads: int | None = None):
    # the same workload as the torch side: no smoothing, no estimate, zero tail, noise 0.25, point body
    cfg = MPPIConfig.paper(samples=k, horizon=t, device=device, noise_std=0.25, cpu_rollout=cpu_rollout,
                           threads=threads)  # fmt: skip
    ctl = MPPIController(cfg, rexrov2("controller"), GOAL)
    return (lambda: ctl.command(STATE)), no_sync  # command() returns on the host


def warp_times(device: str, k: int, t: int, repeats: int, cpu_rollout: str = "lanes", threads=None) -> np.ndarray:
    fn, sync = warp_call(device, k, t, cpu_rollout, threads)
    return time_calls(fn, repeats, sync)


def torch_call(device: str, k: int, t: int):
    import torch
    from pytorch_mppi import MPPI

    dev = torch.device(device)
    dynamics, running_cost, terminal_cost = torch_model(torch, dev)
    sigma = torch.eye(6, device=dev) * 0.25**2
    ctl = MPPI(
        dynamics, running_cost, 13, sigma, num_samples=k, horizon=t, device=dev, terminal_state_cost=terminal_cost,
        lambda_=0.06, u_min=-torch.ones(6, device=dev), u_max=torch.ones(6, device=dev),
    )  # fmt: skip
    x = torch.tensor(STATE, dtype=torch.float32, device=dev)
    sync = torch.cuda.synchronize if dev.type == "cuda" else no_sync
    return (lambda: ctl.command(x).cpu()), sync


def torch_times(device: str, k: int, t: int, repeats: int) -> np.ndarray:
    fn, sync = torch_call(device, k, t)
    return time_calls(fn, repeats, sync)


def row(name, device, k, t, ms, ratio=None, threads=None):
    med, p95 = float(np.median(ms)), float(np.percentile(ms, 95))
    return {"impl": name, "device": device, "K": k, "T": t, "threads": threads, "median_ms": med, "p95_ms": p95,
            "hz": 1e3 / med, "rollout_steps_per_s": k * t / med * 1e3, "ratio": ratio}  # fmt: skip


def print_rows(rows):
    print("| implementation | device | threads | K | T | median ms | p95 ms | Hz | rollout-steps/s | time / warp_mppi |")
    print("|---|---|---:|---:|---:|---:|---:|---:|---:|---:|")
    for r in rows:
        ratio = "" if r["ratio"] is None else f"{r['ratio']:.2f}x"
        threads = "" if r["threads"] is None else r["threads"]
        print(f"| {r['impl']} | {r['device']} | {threads} | {r['K']} | {r['T']} | {r['median_ms']:.3f} "
              f"| {r['p95_ms']:.3f} | {r['hz']:.0f} | {r['rollout_steps_per_s']:.3e} | {ratio} |", flush=True)  # fmt: skip


def group(device, k, t, repeats, rollouts, threads, with_torch, torch_repeats):
    """Rows of one (K, T, threads): warp_mppi per CPU rollout driver (the first is "warp_mppi", the
    others "warp_mppi <driver>") and pytorch_mppi, timed round-robin; ratios to the first."""
    names, calls = [], []
    for i, rollout in enumerate(rollouts):
        names.append("warp_mppi" if i == 0 else f"warp_mppi {rollout}")
        calls.append(warp_call(device, k, t, rollout, threads))
    ms = time_round_robin(calls, repeats)
    if with_torch:  # fewer repeats of the slow one, after the others
        names.append("pytorch_mppi")
        ms.append(torch_times(device, k, t, torch_repeats))
    base = float(np.median(ms[0]))
    return [row(n, device, k, t, m, float(np.median(m)) / base, None if n == "pytorch_mppi" else threads)
            for n, m in zip(names, ms)]  # fmt: skip


def main():
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--device", default="cpu")
    ap.add_argument("--repeats", type=int, default=30)
    ap.add_argument("--samples", type=int, nargs="+", default=[500, 1000, 2000, 4000, 8000, 16384, 65536])
    ap.add_argument("--horizons", type=int, nargs="+", default=[10, 25, 50])
    ap.add_argument("--threads", type=int, nargs="+", default=[1, 2],
                    help="CPU: rollout threads of the sweep (the headline uses MPPIConfig's default)")
    ap.add_argument("--cpu-rollouts", nargs="+", default=["lanes", "scalar"], choices=["lanes", "scalar"],
                    help="CPU: rollout drivers timed; the first is the reference of the ratios")
    ap.add_argument("--torch-max-samples", type=int, default=8000, help="largest K timed with pytorch_mppi")
    ap.add_argument("--json", default=None, help="also write the rows as JSON")
    ap.add_argument("-v", "--verbose", action="store_true", help="show Warp's own messages (banner, compilation)")
    args = ap.parse_args()
    quiet_warp(verbose=args.verbose)
    if args.json and pathlib.Path(args.json).exists():
        raise SystemExit(f"{args.json} exists; choose another --json path")
    cpu = not args.device.startswith("cuda")
    rollouts = args.cpu_rollouts if cpu else ["lanes"]  # CUDA runs the scalar kernel either way
    threads = args.threads if cpu else [None]
    print(f"machine: {platform.node()} {platform.processor() or platform.machine()}, device {args.device}")
    try:
        import pytorch_mppi  # noqa: F401
        import torch

        have_torch = True
        if cpu:
            print(f"torch {torch.__version__}, {torch.get_num_threads()} intra-op threads")
    except ImportError:
        have_torch = False
        print("pytorch_mppi not installed (pip install '.[bench]'): warp_mppi rows only")

    torch_repeats = max(5, args.repeats // 3)
    default_threads = max(1, min(os.cpu_count() or 1, 2000 // 500, 8)) if cpu else None  # MPPIConfig's threads=None
    rows = group(args.device, 2000, 25, args.repeats, rollouts, default_threads, have_torch, torch_repeats)
    print("headline (K=2000, T=25, RK2):")
    print_rows(rows)
    sweep = []
    for t in args.horizons:
        for k in args.samples:
            for i, n in enumerate(threads):
                with_torch = have_torch and t == 25 and k <= args.torch_max_samples and i == 0
                sweep += group(args.device, k, t, args.repeats, rollouts, n, with_torch, torch_repeats)
    print("\nsweep:")
    print_rows(sweep)
    if args.json:  # atomically, and never over a file that appeared during the run
        files.write_text(args.json, json.dumps({"device": args.device, "headline": rows, "sweep": sweep}, indent=2))


if __name__ == "__main__":
    main()
