"""Closed-loop behaviour on the shipped scenarios (issue #2 acceptance items)."""

from __future__ import annotations

import numpy as np
import pytest

from ftaic.metrics import steady_state_error, summary
from ftaic.scenario import load_scenario
from ftaic.sim.build import build_run
from ftaic.sim.closed_loop import run_batch, simulate, simulate_batch

from .conftest import SCENARIOS, SUMMARY_KEYS, noise_free, shortened


def test_noise_free_authors_aic_reaches_goal_within_1e4():
    s = noise_free(load_scenario(SCENARIOS / "authors_matlab_aic.toml"))
    r = simulate(s)
    final_error = np.abs(r.q[-1] - r.goal[-1])
    assert r.t[-1] == pytest.approx(10.0 - 1e-3)
    assert np.all(final_error <= 1e-4), final_error


def test_noise_free_uaic_paper_reaches_each_target(paper_healthy):
    r = simulate(noise_free(paper_healthy))
    e_ss = steady_state_error(r)
    assert len(e_ss) == 2
    for e in e_ss:
        assert np.all(np.abs(e) <= 1e-3), e_ss


def test_uaic_beliefs_unbiased_compared_with_aic(paper_healthy):
    """Mean |μ_q − q| over 2 s after each goal change: u-AIC ≤ AIC / 10, per joint."""
    aic = paper_healthy.updated({"controller": {"type": "aic"}})
    seeds = [11, 12, 13]
    errs = {}
    for name, s in (("uaic", paper_healthy), ("aic", aic)):
        r = simulate_batch(s, seeds)
        err = np.abs(r.mu_q - r.q)
        errs[name] = [err[:, k : k + 2000].mean(axis=(0, 1)) for k in (0, 7500)]
    for u_err, a_err in zip(errs["uaic"], errs["aic"], strict=True):
        assert np.all(u_err <= a_err / 10), (u_err, a_err)


def test_batch_trial_equals_single_run_bit_for_bit(paper_healthy):
    s = shortened(paper_healthy, 0.3)
    batch = simulate_batch(s, [5, 6, 7])
    single = simulate(s, seed=6)
    for name in ("q", "dq", "mu_q", "mu_dq", "u", "F", "y_v"):
        np.testing.assert_array_equal(getattr(batch.trial(1), name), getattr(single, name))


def test_same_seed_same_run_and_different_seed_differs(paper_healthy):
    s = shortened(paper_healthy, 0.2)
    a, b, c = simulate(s, seed=3), simulate(s, seed=3), simulate(s, seed=4)
    np.testing.assert_array_equal(a.q, b.q)
    np.testing.assert_array_equal(a.mu_q, b.mu_q)
    assert not np.array_equal(a.mu_q, c.mu_q)


def test_control_delay_applies_previous_command():
    s = shortened(load_scenario(SCENARIOS / "authors_matlab_aic.toml"), 0.05)
    setup = build_run(s)
    r = run_batch(setup, [1]).trial(0)
    # u_applied(k) is the command of step k-1: replay the controller to get the commands
    assert np.all(r.u[0] == 0.0)
    s0 = s.updated({"simulation": {"control_delay_steps": 0}})
    r0 = simulate(s0)
    assert not np.allclose(r0.u[0], 0.0)  # delay 0 applies u_0 within step 0


def test_block_disturbance_holds_arm_still():
    s = shortened(load_scenario(SCENARIOS / "authors_matlab_aic_block.toml"), 5.5)
    r = simulate(s)
    # the authors' 3 s block is 2999 steps (docs/conventions.md#faults-and-disturbances)
    k0, k1 = 2000, 2000 + 2999
    held = r.q[k0 + 1 : k1 + 1]
    np.testing.assert_array_equal(held, np.broadcast_to(r.q[k0 + 1], held.shape))
    np.testing.assert_array_equal(r.dq[k0 + 1 : k1 + 1], 0.0)
    assert not np.array_equal(r.q[k1 + 1], r.q[k1 + 2])  # moving again after the block


def test_camera_at_lower_frame_rate_skips_missing_frames(paper_healthy):
    s = shortened(paper_healthy, 0.5).updated({"sensors": {"camera": {"rate_hz": 100.0}}})
    r = simulate(s)
    frames = np.isfinite(r.y_v[:, 0])
    assert frames.sum() == 50 and frames[0] and frames[10] and not frames[1]
    assert np.all(np.isnan(r.residual[~frames, 4:]))
    assert np.all(np.isfinite(r.mu_q))


def test_summary_fields(paper_healthy):
    r = simulate(shortened(paper_healthy, 1.0))
    sm = summary(r)
    for key in SUMMARY_KEYS:
        assert key in sm
    assert len(sm["e_ss"]) == 2 and sm["seed"] == paper_healthy.simulation.seed
