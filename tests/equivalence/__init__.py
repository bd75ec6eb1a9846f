"""Equation-by-equation equivalence of the NumPy reference and the compiled (numba) path
(issue #11, item 3): for each pair (reference function, compiled function) a hypothesis test
draws physically sensible inputs and holds the two equal to a stated tolerance (the
module-level ``*_TOL`` constants, each with the reason for its size). The largest
difference measured per pair is printed at the end of the run
(``FTAIC_EQUIVALENCE_REPORT=file.json`` also writes it to a file).

:data:`EQUATIONS` maps each of the paper's equation numbers to the tests that check it,
as ``"<module>.py::<test function>"`` of this package (``test_registry.py`` checks that every
entry names a test here).
"""

from __future__ import annotations

EQUATIONS: dict[int, list[str]] = {
    # the standard AIC
    5: ["test_aic.py::test_model_prediction_errors", "test_aic.py::test_gradients"],
    6: ["test_aic.py::test_free_energy"],
    7: ["test_aic.py::test_belief_update"],
    8: ["test_aic.py::test_action_update"],
    # the u-AIC
    11: ["test_uaic.py::test_free_energy_uaic", "test_uaic.py::test_free_energy_terms"],
    12: ["test_uaic.py::test_predict_constant_velocity", "test_uaic.py::test_predict"],
    13: ["test_camera.py::test_se_kernel", "test_panda.py::test_gp_7d"],
    14: [
        "test_camera.py::test_gp_mean_and_jacobian",
        "test_camera.py::test_gp_table",
        "test_camera.py::test_observation_model_dispatch",
        "test_panda.py::test_gp_7d",
    ],
    15: [
        "test_uaic.py::test_belief_update",
        "test_isolation.py::test_fp_gradient_step",
        "test_isolation.py::test_fv_gradient_step",
    ],
    16: ["test_uaic.py::test_action_update"],
    17: ["test_uaic.py::test_action_update"],
    # fault detection, isolation and recovery
    22: ["test_detection.py::test_evaluate"],
    23: ["test_detection.py::test_mahalanobis_sq", "test_detection.py::test_evaluate"],
    24: ["test_detection.py::test_chebyshev_bound", "test_detection.py::test_evaluate"],
    25: ["test_isolation.py::test_fp_gradient_step"],
    26: ["test_isolation.py::test_fv_gradient_step"],
    27: ["test_isolation.py::test_zero_precision", "test_isolation.py::test_recovery_modes"],
}
