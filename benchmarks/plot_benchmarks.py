"""Plot ms per command against K (T = 25) from JSON files written by vs_pytorch_mppi.py --json.

Usage: python benchmarks/plot_benchmarks.py CPU.json GPU.json [...] --out docs/benchmarks.png [--force]
(needs matplotlib: pip install ".[plot]")
"""

import argparse
import json
import pathlib

from warp_mppi import files


def main():
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("inputs", nargs="+")
    ap.add_argument("--labels", nargs="+", default=None, help="one label per input (default: its device)")
    ap.add_argument("--horizon", type=int, default=25)
    ap.add_argument("--out", default="docs/benchmarks.png")
    ap.add_argument("--force", action="store_true")
    args = ap.parse_args()
    try:
        out = files.check_path(args.out, "--out")  # a regular file or none: never a device or a FIFO
    except ValueError as exc:
        raise SystemExit(str(exc)) from None
    if out.exists() and not args.force:
        raise SystemExit(f"{out} exists; pass --force to overwrite it")
    fig, ax = plt.subplots(figsize=(7, 4.5))
    for i, path in enumerate(args.inputs):
        data = json.loads(pathlib.Path(path).read_text())
        label = args.labels[i] if args.labels else data["device"]
        for impl, style in (("warp_mppi", "-o"), ("warp_mppi scalar", ":^"), ("pytorch_mppi", "--s")):
            rows = sorted((r for r in data["sweep"] if r["impl"] == impl and r["T"] == args.horizon), key=lambda r: r["K"])
            if rows:
                ax.plot([r["K"] for r in rows], [r["median_ms"] for r in rows], style, label=f"{impl}, {label}")
    ax.set_xscale("log", base=2)
    ax.set_yscale("log")
    ax.set_xlabel("samples K")
    ax.set_ylabel(f"ms per command (median), T = {args.horizon}")
    ax.grid(alpha=0.3, which="both")
    ax.legend(fontsize=8)
    fig.tight_layout()
    out.parent.mkdir(parents=True, exist_ok=True)
    with files.atomic_path(out, overwrite=args.force) as temp:  # complete or absent
        fig.savefig(temp, dpi=110)
    print(f"wrote {out}")


if __name__ == "__main__":
    main()
