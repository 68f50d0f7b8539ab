"""Learning how the real vehicle moves: defaults that fit the controller's vehicle, and the online
model correction (velocity-dependent damping plus a constant wrench)."""

import numpy as np
import pytest
from warp_mppi import load
from warp_mppi.control import MPPIBatch, MPPIConfig, MPPIController
from warp_mppi.control.mppi import PAPER_STATE_WEIGHTS
from warp_mppi.sim import Simulator
from warp_mppi.state import make_state

GOAL = make_state([2.0, 0.0, -50.0])

# -- defaults that fit the vehicle -------------------------------------------------------------------


def test_default_weights_resolve_for_the_vehicle():
    assert MPPIConfig().state_weights is None and MPPIConfig().terminal_weights is None
    assert MPPIConfig.paper().state_weights == PAPER_STATE_WEIGHTS
    small = load("bluerov2-heavy", variant="controller")
    s = small.hull.size[0] / 2.6  # the RexROV2's hull length: its weights are the paper's
    want = np.array(PAPER_STATE_WEIGHTS)
    want[[0, 1, 2, 4, 5, 6]] /= s**2
    cfg = MPPIConfig(samples=64, horizon=5)
    ctl = MPPIController(cfg, small, GOAL)
    np.testing.assert_allclose(ctl.state_weights, want, rtol=1e-12)
    np.testing.assert_allclose(ctl.terminal_weights, np.r_[100.0 * want[:4], np.zeros(6)], rtol=1e-12)
    big = MPPIController(cfg, load("rexrov2", variant="controller"), GOAL)
    np.testing.assert_array_equal(big.state_weights, PAPER_STATE_WEIGHTS)
    paper = MPPIController(MPPIConfig.paper(samples=64, horizon=5), small, GOAL)
    np.testing.assert_array_equal(paper.state_weights, PAPER_STATE_WEIGHTS)
    given = MPPIController(cfg.replace(state_weights=[1.0] * 10), small, GOAL)
    np.testing.assert_array_equal(given.state_weights, [1.0] * 10)
    batch = MPPIBatch.from_configs([cfg, cfg.replace(seed=1)], small, np.array([GOAL, GOAL]))
    np.testing.assert_allclose(batch.state_weights, [want, want], rtol=1e-12)


def test_readme_loop_on_the_bluerov2_heavy_with_payload_holds_depth():
    """The README's loop with the BlueROV2 Heavy, 0.5 kg heavier than its model, and MPPIConfig():
    mean |z error| over the last 10 s <= 0.05 m (with the RexROV2's weights it sagged 0.19 m)."""
    ctl = MPPIController(MPPIConfig(), load("bluerov2-heavy", variant="controller"), GOAL)
    plant = Simulator(load("bluerov2-heavy", payload_kg=0.5))
    x = make_state([0.0, 0.0, -50.0])
    plant.reset(x)
    z = []
    for _ in range(600):
        x = plant.step(ctl.command(x), 0.1)[0]
        z.append(x[2])
    assert np.mean(np.abs(np.array(z[-100:]) + 50.0)) <= 0.05
