"""Identification from logs: fly the excitation manoeuvre on a plant with known scaled damping, added
mass and buoyancy, log it as the project's result CSV, fit with ``warp-mppi identify`` and compare."""

import numpy as np
import pytest
import yaml
from warp_mppi import identify, load
from warp_mppi.cli import main
from warp_mppi.experiments.runner import make_controller, run
from warp_mppi.experiments.scenario import load_scenario

DAMPING = (1.3, 0.8, 1.2, 0.9, 1.1, 1.25)
ADDED = (1.2, 0.9, 1.1, 1.3, 0.8, 1.15)


@pytest.fixture(scope="module")
def flown(tmp_path_factory):
    """The manoeuvre written by the CLI, flown by MPPI on the BlueROV2 Heavy's plant (stock buoyancy:
    about 1 N heavy) with scaled damping and added mass; the log as a result CSV."""
    d = tmp_path_factory.mktemp("identify")
    assert main(["identify", "--vehicle", "bluerov2-heavy", "--manoeuvre", str(d / "manoeuvre.yaml")]) == 0
    data = yaml.safe_load((d / "manoeuvre.yaml").read_text())
    data.update(plant_damping_scale=list(DAMPING), plant_added_mass_scale=list(ADDED), buoyancy="stock")
    (d / "plant.yaml").write_text(yaml.safe_dump(data))
    sc = load_scenario(d / "plant.yaml")
    result = run(sc, make_controller("mppi", sc))
    assert result.goal_index[-1] == len(sc.waypoints) - 1  # the whole manoeuvre was flown
    result.save(d, stem="log")
    return d, sc.plant_vehicle()


def _truth(v):
    out = {}
    for i, a in enumerate(("x", "y", "z", "roll", "pitch", "yaw")):
        out[f"linear_damping.{a}"] = v.damping_linear[i, i]
        out[f"quadratic_damping.{a}"] = v.damping_quadratic[i, i]
        out[f"added_mass.{a}"] = v.added_mass[i, i]
    out["buoyancy"] = v.buoyancy_force
    for i, a in enumerate("xyz"):
        out[f"center_of_buoyancy.{a}"] = v.r_b[i]
    return out


def _kind(name):
    """Parameters of one kind share a unit: translational and rotational axes apart."""
    quantity, _, axis = name.partition(".")
    return (quantity, axis in ("roll", "pitch", "yaw"))


def test_identify_recovers_every_parameter(flown, capsys):
    d, plant = flown
    code = main(["identify", str(d / "log.csv"), "--vehicle", "bluerov2-heavy", "--output", str(d / "fitted.yaml"),
                 "--physics-dt", "0.01"])  # fmt: skip
    assert code == 0
    printed = capsys.readouterr().out
    assert "std error" in printed and "residual RMS" in printed
    fitted = _truth(load(d / "fitted.yaml"))  # the written file loads, with the fitted values
    truth = _truth(plant)
    for name, want in truth.items():
        biggest = max(abs(v) for k, v in truth.items() if _kind(k) == _kind(name))
        err = abs(fitted[name] - want)
        assert err <= 0.05 * abs(want) or (abs(want) < 0.02 * biggest and err <= 0.02 * biggest), (name, fitted[name], want)
    # the stock buoyancy differs from the file's neutral default by the 1 N the fit must see
    assert abs(fitted["buoyancy"] - plant.buoyancy_force) < 0.2 * abs(plant.net_buoyancy)


def test_identify_errors(flown, tmp_path):
    d, _ = flown
    assert main(["identify", str(d / "log.csv"), "--vehicle", "bluerov2-heavy", "--output", str(d / "fitted2.yaml")]) == 0
    assert main(["identify", str(d / "log.csv"), "--vehicle", "bluerov2-heavy", "--output", str(d / "fitted2.yaml")]) == 2
    assert main(["identify", "--vehicle", "bluerov2-heavy"]) == 2  # nothing to do
    bad = tmp_path / "short.csv"
    bad.write_text("time,x0\n0,0\n")
    with pytest.raises(ValueError, match="missing column 'x1'"):
        identify.read_csv(bad, load("bluerov2-heavy"))
    assert main(["identify", str(bad), "--vehicle", "bluerov2-heavy"]) == 2
    assert main(["identify", str(d / "log.csv"), "--vehicle", "no-such-rov"]) == 2
