"""The tabulated GP of the fast path: error against the exact GP, consistency, fallback."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from ftaic.gp import GPSettings, TabulatedGP, fitted_camera_model
from ftaic.robots import Planar2DOF

BOX = GPSettings()


@pytest.fixture(scope="module")
def exact():
    return fitted_camera_model(Planar2DOF(), GPSettings())


@pytest.fixture(scope="module")
def table(exact):
    return TabulatedGP.build(exact, BOX.box_low, BOX.box_high, 128)


def test_error_against_exact_gp_is_far_below_camera_noise(table):
    err_mean, err_jac = table.max_error(samples=20000, seed=3)
    print(f"\n  tabulated GP (128²): max mean error {err_mean:.2e} m, Jacobian {err_jac:.2e} m/rad")
    assert err_mean <= 1e-7  # σ_v = 1e-2 m
    assert err_jac <= 1e-5


def test_coarser_grid_is_worse(exact):
    coarse = TabulatedGP.build(exact, BOX.box_low, BOX.box_high, 32).max_error(2000, 1)[0]
    fine = TabulatedGP.build(exact, BOX.box_low, BOX.box_high, 128).max_error(2000, 1)[0]
    assert fine < coarse / 50


def test_nodes_reproduce_the_exact_gp(exact, table):
    q = np.stack([table.low + table.step * np.array([5, 7]), table.low + table.step * [64, 3]])
    np.testing.assert_allclose(table.mean(q), exact.mean(q), atol=1e-12)
    np.testing.assert_allclose(
        table.mean_and_jacobian(q)[1], exact.mean_and_jacobian(q)[1], atol=1e-10
    )


@settings(max_examples=60, deadline=None)
@given(st.floats(-1.8, 1.8), st.floats(-1.8, 1.8))
def test_jacobian_is_the_derivative_of_the_interpolant(table, q1, q2):
    q = np.array([q1, q2])
    _, jac = table.mean_and_jacobian(q)
    h = 1e-6
    fd = np.stack(
        [(table.mean(q + h * e) - table.mean(q - h * e)) / (2 * h) for e in np.eye(2)], axis=-1
    )
    np.testing.assert_allclose(jac, fd, rtol=1e-5, atol=1e-7 * max(1.0, np.abs(jac).max()))


def test_outside_the_box_falls_back_to_the_exact_gp(exact, table):
    q = np.array([[2.5, 0.0], [0.0, -2.2]])
    m, j = table.mean_and_jacobian(q)
    em, ej = exact.mean_and_jacobian(q)
    np.testing.assert_array_equal(m, em)
    np.testing.assert_array_equal(j, ej)


def test_fast_path_with_table_equals_reference_with_table():
    from ftaic.fast.driver import run_batch_fast
    from ftaic.scenario import load_scenario
    from ftaic.sim.build import build_run
    from ftaic.sim.closed_loop import run_batch

    from .conftest import SCENARIOS, shortened

    s = shortened(load_scenario(SCENARIOS / "paper_healthy.toml"), 0.6).updated(
        {"sensors": {"camera": {"gp_evaluation": "table"}}}
    )
    setup = build_run(s)
    ref, fast = run_batch(setup, [4, 5]), run_batch_fast(setup, [4, 5], workers=1)
    for name in ("q", "dq", "mu_q", "mu_dq", "residual"):
        np.testing.assert_allclose(getattr(fast, name), getattr(ref, name), atol=1e-9)
