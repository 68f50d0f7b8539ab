"""Render the README picture: the obstacle scenario seen from above and from the side, with the
executed path, the vehicle's hull box along it, the plan and the sampled rollouts of a few steps
coloured by weight (needs matplotlib: pip install ".[plot]").

    python scenarios/render_picture.py [--scenario obstacles-over-under] [--out docs/obstacles.png]
        [--steps 40 80 120] [--rollouts 64] [--seed 0] [--force]
"""

import argparse
import pathlib

import numpy as np
from scipy.spatial import ConvexHull

from warp_mppi import files
from warp_mppi.devices import quiet_warp
from warp_mppi.control import MPPIConfig
from warp_mppi.experiments import get_scenario, make_controller, run
from warp_mppi.experiments.study import Progress
from warp_mppi.obstacles import Cylinder
from warp_mppi.state import rotation_matrix


class Snapshots:
    """Duck-typed recorder for :func:`warp_mppi.experiments.run` keeping rollouts at chosen steps."""

    def __init__(self, steps, rollouts):
        self.steps, self.rollouts, self.taken = set(steps), rollouts, {}

    def log_step(self, step, sim_time, state, command, thrusts, controller, compute_ms):
        if step in self.steps:
            w = controller.weights
            idx = np.unique(np.concatenate([[np.argmax(w)], np.linspace(0, len(w) - 1, self.rollouts, dtype=int)]))
            self.taken[step] = (controller.rollout_positions[idx], w[idx], controller.predict(state)[:, :3])


def draw_cylinder(ax, ob, axes, color):
    from matplotlib.patches import Circle, Rectangle

    i, j = axes
    a = ob.p2 - ob.p1
    if abs(a[i]) < 1e-9 and abs(a[j]) < 1e-9:  # axis seen end-on: a disc
        ax.add_patch(Circle((ob.p1[i], ob.p1[j]), ob.radius, color=color, alpha=0.5))
        return
    lo = np.minimum(ob.p1, ob.p2)
    hi = np.maximum(ob.p1, ob.p2)
    w = hi[i] - lo[i] if abs(a[i]) > 1e-9 else 2 * ob.radius
    h = hi[j] - lo[j] if abs(a[j]) > 1e-9 else 2 * ob.radius
    x0 = lo[i] if abs(a[i]) > 1e-9 else ob.p1[i] - ob.radius
    y0 = lo[j] if abs(a[j]) > 1e-9 else ob.p1[j] - ob.radius
    ax.add_patch(Rectangle((x0, y0), w, h, color=color, alpha=0.5))


def draw_hull(ax, hull, state, axes, **style):
    """The outline of the hull box at ``state``, projected on the plane of ``axes``."""
    from matplotlib.patches import Polygon

    signs = np.array([[sx, sy, sz] for sx in (-1, 1) for sy in (-1, 1) for sz in (-1, 1)])
    corners = state[:3] + (hull.center + signs * hull.size / 2) @ rotation_matrix(state[3:7]).T
    flat = corners[:, list(axes)]
    ax.add_patch(Polygon(flat[ConvexHull(flat).vertices], closed=True, **style))


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=" ".join(__doc__.split("\n\n")[0].split()))
    ap.add_argument("--scenario", default="obstacles-over-under", help="scenario to draw (default obstacles-over-under)")
    ap.add_argument("--out", default="docs/obstacles.png", help="PNG file to write (default docs/obstacles.png)")
    ap.add_argument("--steps", type=int, nargs="+", default=[40, 80, 120], help="control steps whose rollouts are drawn")
    ap.add_argument("--rollouts", type=int, default=64, help="rollouts drawn per step (64)")
    ap.add_argument("--seed", type=int, default=0, help="MPPI seed (0)")
    ap.add_argument("--vehicle", default="rexrov2", help="built-in vehicle name or vehicle YAML file (rexrov2)")
    ap.add_argument("--force", action="store_true", help="overwrite an existing picture")
    ap.add_argument("-v", "--verbose", action="store_true", help="show Warp's own messages (banner, compilation)")
    args = ap.parse_args(argv)
    try:
        import matplotlib
    except ImportError:
        raise SystemExit("render_picture.py: error: it needs matplotlib: pip install '.[plot]'") from None
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    quiet_warp(verbose=args.verbose)
    out = pathlib.Path(args.out)
    if out.exists() and not args.force:
        raise SystemExit(f"{out} exists; pass --force to overwrite it")
    sc = get_scenario(args.scenario, duration=max(args.steps) / 10 + 30.0, vehicle=args.vehicle)
    hull = sc.plant_vehicle().hull
    cfg = MPPIConfig(state_weights=sc.state_weights, store_rollouts=True, seed=args.seed)
    snaps = Snapshots(args.steps, args.rollouts)
    result = run(sc, make_controller("mppi", sc, config=cfg), recorder=snaps, progress=Progress(1).start(args.scenario))
    fig, axs = plt.subplots(2, 1, figsize=(10, 6.5), sharex=True)
    cmap = plt.get_cmap("viridis")
    for ax, (j, label) in zip(axs, [(1, "y (m)"), (2, "z (m)")]):
        for ob in sc.obstacles:
            if isinstance(ob, Cylinder):
                draw_cylinder(ax, ob, (0, j), "tab:red")
        for step, (pos, w, plan) in sorted(snaps.taken.items()):
            order = np.argsort(w)
            for k in order:
                ax.plot(pos[k, :, 0], pos[k, :, j], color=cmap(np.sqrt(w[k] / w.max())), lw=0.6, alpha=0.7)
            ax.plot(plan[:, 0], plan[:, j], color="tab:cyan", lw=2)
        ax.plot(result.states[:, 0], result.states[:, j], color="k", lw=1.8, label="executed path")
        for k in range(0, len(result.states), 20):
            draw_hull(ax, hull, result.states[k], (0, j), fill=False, ec="0.35", lw=0.6)
        for step in snaps.taken:
            draw_hull(ax, hull, result.states[step], (0, j), fc="gold", ec="k", lw=0.8, alpha=0.8)
        ax.plot(*[[w[i] for w in sc.waypoints] for i in (0, j)], "g*", ms=14, label="goal")
        ax.set_ylabel(label)
        ax.set_aspect("equal")
        ax.grid(alpha=0.3)
    axs[0].set_title(f"{sc.name}: MPPI K=2000, T=25 — rollouts (colour = weight), plan (cyan), path and hull (black)")
    axs[0].legend(loc="upper left")
    axs[0].set_ylim(-4, 4)
    axs[1].set_ylim(-54, -46)
    axs[1].set_xlabel("x (m)")
    fig.tight_layout()
    out.parent.mkdir(parents=True, exist_ok=True)
    with files.atomic_path(out, overwrite=args.force) as temp:  # complete or absent, never half a picture
        fig.savefig(temp, dpi=110)
    print(f"wrote {out}")
    return 0


if __name__ == "__main__":
    main()
