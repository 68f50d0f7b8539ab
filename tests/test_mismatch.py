"""Model mismatch as a test condition: the damping and added-mass scale modifiers of the vehicle
loader, and scenarios whose plant has them while MPPI's model keeps the file's."""

import numpy as np
import pytest
import reference
from warp_mppi import model
from warp_mppi.experiments import get_scenario
from warp_mppi.experiments.scenario import load_scenario
from warp_mppi.vehicles import VehicleFileError, load

VEHICLES = ("rexrov2", "bluerov2-heavy")


@pytest.mark.parametrize("name", VEHICLES)
def test_scales_multiply_each_axis_and_keep_symmetry(name):
    base = load(name)
    lin = np.array([0.5, 2.0, 1.0, 1.5, 0.7, 3.0])
    quad = np.array([1.2, 0.4, 2.0, 1.0, 1.1, 0.9])
    mass = np.array([0.7, 1.5, 1.0, 1.2, 0.8, 1.4])
    v = load(name, linear_damping_scale=lin, quadratic_damping_scale=quad, added_mass_scale=mass)
    r = np.sqrt(mass)
    # diagonal i times s_i, off-diagonal ij times sqrt(s_i s_j) (RexROV2's full added mass has some)
    np.testing.assert_allclose(v.added_mass, base.added_mass * np.outer(r, r), rtol=1e-15)
    np.testing.assert_allclose(np.diag(v.damping_linear), np.diag(base.damping_linear) * lin, rtol=1e-15)
    np.testing.assert_allclose(np.diag(v.damping_quadratic), np.diag(base.damping_quadratic) * quad, rtol=1e-15)
    asym = lambda m: np.abs(m - m.T).max() / np.abs(m).max()  # noqa: E731 (the file's is 1e-4: 10.774 / 10.775)
    assert asym(v.added_mass) <= asym(base.added_mass) * max(mass) / min(mass) + 1e-15
    both = load(name, damping_scale=2.0, linear_damping_scale=lin)  # the two multiply
    np.testing.assert_allclose(np.diag(both.damping_linear), np.diag(base.damping_linear) * 2.0 * lin, rtol=1e-15)
    np.testing.assert_allclose(both.damping_quadratic, 2.0 * base.damping_quadratic, rtol=1e-15)
    assert "damping" in both.source and "damping" not in base.source
    # the rest of the vehicle is unchanged
    assert v.mass == base.mass and np.array_equal(v.inertia, base.inertia) and v.volume == base.volume


@pytest.mark.parametrize("name", VEHICLES)
def test_scaled_plant_dynamics_match_the_reference(name):
    """The kernel model of a scaled vehicle against the float64 reference with the file's matrices
    scaled by hand."""
    base = load(name)
    s = np.array([0.5, 2.0, 0.4, 1.65, 1.0, 2.0])
    a = np.array([0.7, 1.5, 1.0, 1.2, 0.9, 1.3])
    v = load(name, damping_scale=s, added_mass_scale=a)

    class Scaled:  # the file's parameters, scaled as the docs say, with no loader code
        pass

    ref = Scaled()
    for k in ("mass", "inertia", "r_g", "r_b", "volume", "gravity", "density"):
        setattr(ref, k, getattr(base, k))
    ref.added_mass = np.sqrt(a)[:, None] * base.added_mass * np.sqrt(a)[None, :]
    ref.damping_linear = np.sqrt(s)[:, None] * base.damping_linear * np.sqrt(s)[None, :]
    ref.damping_quadratic = np.sqrt(s)[:, None] * base.damping_quadratic * np.sqrt(s)[None, :]
    rng = np.random.default_rng(3)
    x = reference.random_states(rng, 16)
    x[:, 7:] *= 0.5
    tau = reference.random_wrenches(rng, 16) * (base.action_limits / 2500.0 if name != "rexrov2" else 1.0)
    got = model.derivative(v, x, tau)
    want = np.array([reference.derivative(ref, xi, ti) for xi, ti in zip(x, tau)])
    np.testing.assert_allclose(got[:, 7:], want[:, 7:], rtol=2e-4, atol=2e-4 * np.abs(want[:, 7:]).max())
    # and it differs from the unscaled vehicle (the scales reach the model)
    assert np.abs(model.derivative(base, x, tau)[:, 7:] - got[:, 7:]).max() > 1e-2 * np.abs(want[:, 7:]).max()


@pytest.mark.parametrize(
    "kwargs, key, words",
    [
        ({"damping_scale": 0.0}, "damping_scale", ">= 0.01"),
        ({"damping_scale": 101.0}, "damping_scale", "<= 100"),
        ({"damping_scale": float("nan")}, "damping_scale", "finite"),
        ({"damping_scale": True}, "damping_scale", "boolean"),
        ({"damping_scale": "2"}, "damping_scale", "6 numbers"),
        ({"linear_damping_scale": (1.0, 2.0)}, "linear_damping_scale", "got 2 values"),
        ({"quadratic_damping_scale": (1, 1, 1, 1, 1, -1)}, "quadratic_damping_scale[5]", ">= 0.01"),
        ({"added_mass_scale": (1, 1, float("inf"), 1, 1, 1)}, "added_mass_scale[2]", "finite"),
    ],
)
def test_bad_scales_name_the_parameter(kwargs, key, words):
    with pytest.raises(VehicleFileError) as err:
        load("rexrov2", **kwargs)
    assert err.value.key == key and words in err.value.problem


def test_scenario_scales_the_plant_only(tmp_path):
    sc = get_scenario("forward", plant_damping_scale=(2.0, 1, 1, 1, 1, 1), plant_added_mass_scale=0.7)
    plant, ctl = sc.plant_vehicle(), sc.controller_vehicle()
    file = load("rexrov2")
    assert plant.damping_linear[0, 0] == 2.0 * file.damping_linear[0, 0]
    assert np.allclose(np.diag(plant.added_mass), 0.7 * np.diag(file.added_mass))
    assert np.array_equal(np.diag(ctl.damping_linear), np.diag(file.damping_linear))
    assert sc.plant_added_mass_scale == (0.7,) * 6
    with pytest.raises(ValueError, match="damping_scale"):
        get_scenario("forward", plant_damping_scale=500.0)
    p = tmp_path / "mismatch.yaml"
    p.write_text("name: m\nwaypoints: [[1, 0, -50]]\nplant_damping_scale: [0.5, 0.35, 0.4, 1, 1, 1.65]\n")
    assert load_scenario(p).plant_vehicle().damping_quadratic[1, 1] == pytest.approx(0.35 * file.damping_quadratic[1, 1])
    p.write_text("name: m\nwaypoints: [[1, 0, -50]]\nplant_damping_scale: [0.5, true, 1, 1, 1, 1]\n")
    with pytest.raises(ValueError, match="plant_damping_scale"):
        load_scenario(p)
