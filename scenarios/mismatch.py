"""Model mismatch: the plant's damping differs from MPPI's model, the controller is told nothing.
MPPI with the online damping adaptation (``adapt_damping=True``, opt-in) against the default
constant-wrench estimate alone (``adapt_damping=False``, the estimator before issue 27):

* RexROV2 forward (10 m): plant damping x 1, x 0.5 and x 2 on every axis, and x 2 on each axis alone;
* BlueROV2 Heavy: 2 m forward, 1 m down and 90 degrees of yaw with plant damping (0.5, 0.35, 0.4) in
  surge, sway, heave and 1.65 in yaw.

    python scenarios/mismatch.py [--device cpu] [--seed 0] [--out DIR] [--batch N]

Reports approach overshoot (x), final error, steady error and the largest roll and pitch.
"""

import numpy as np

from warp_mppi.experiments.study import add_batch_arguments, emit, main_guard, markdown_table, run_study, script_parser
from warp_mppi.state import make_state

AXES = ("x", "y", "z", "roll", "pitch", "yaw")
BLUEROV2_SCALE = (0.5, 0.35, 0.4, 1.0, 1.0, 1.65)


def _bluerov2_changes() -> dict:
    yaw = np.pi / 2
    goal = make_state([2.0, 0.0, -51.0], (0.0, 0.0, np.sin(yaw / 2), np.cos(yaw / 2)))
    return {"waypoints": (goal,), "plant_damping_scale": BLUEROV2_SCALE}


def cases() -> list[dict]:
    plants = [("all x 1", 1.0), ("all x 0.5", 0.5), ("all x 2", 2.0)]
    plants += [(f"{a} x 2", tuple(2.0 if j == i else 1.0 for j in range(6))) for i, a in enumerate(AXES)]
    out = []
    for adapt in (True, False):
        for label, scale in plants:
            out.append({"scenario_name": "forward", "controller": "mppi", "vehicle": "rexrov2", "label": label,
                        "scenario_changes": {"plant_damping_scale": scale},
                        "config_changes": {"adapt_damping": adapt}})  # fmt: skip
        out.append({"scenario_name": "forward", "controller": "mppi", "vehicle": "bluerov2-heavy",
                    "label": "BlueROV2 (0.5, 0.35, 0.4, 1, 1, 1.65)", "scenario_changes": _bluerov2_changes(),
                    "config_changes": {"adapt_damping": adapt}})  # fmt: skip
    return out


def tilt_deg(states: np.ndarray) -> tuple[float, float]:
    """Largest |roll| and |pitch| (degrees) along a run."""
    x, y, z, w = states[:, 3:7].T
    roll = np.arctan2(2 * (w * x + y * z), 1 - 2 * (x * x + y * y))
    pitch = np.arcsin(np.clip(2 * (w * y - z * x), -1.0, 1.0))
    return float(np.degrees(np.max(np.abs(roll)))), float(np.degrees(np.max(np.abs(pitch))))


def main(argv=None) -> int:
    p = script_parser(__doc__.splitlines()[0])
    add_batch_arguments(p)
    args = p.parse_args(argv)
    stem = lambda c: (f"mismatch_{c['vehicle']}_{c['label'].split(' (')[0].replace(' ', '')}"  # noqa: E731
                      f"_{'adapt' if c['config_changes']['adapt_damping'] else 'constant'}")  # fmt: skip
    rows = []
    for case, r in run_study(args, cases(), stem=stem, tables=["mismatch"]):
        m = r.metrics
        roll, pitch = tilt_deg(r.states)
        estimator = "damping + constant" if case["config_changes"]["adapt_damping"] else "constant only"
        rows.append([case["label"], estimator, m["approach_overshoot"]["x"], m["final_error"], m["steady_error"]["x"],
                     roll, pitch])  # fmt: skip
    header = ["plant damping", "estimate", "approach overshoot x (m)", "final error (m)", "steady x (m)",
              "max roll (deg)", "max pitch (deg)"]  # fmt: skip
    emit(args, "mismatch", markdown_table(header, rows))
    return 0


if __name__ == "__main__":
    main_guard(main)
