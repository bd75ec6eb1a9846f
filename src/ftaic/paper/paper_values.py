"""Figures printed in the paper, kept apart so nothing computed is ever mistaken for them.

Table I of Baioumy et al. (2021): steady-state error e_ss and belief RMSE per joint, with and
without recovery, for the encoder freeze and the camera bias (u-AIC, 2-DOF arm).
"""

from __future__ import annotations

TABLE1: dict[tuple[str, bool, str, int], float] = {
    ("encoder", True, "e_ss", 1): -2.7e-3,
    ("encoder", True, "e_ss", 2): -1.5e-3,
    ("encoder", True, "rmse", 1): 3.0e-3,
    ("encoder", True, "rmse", 2): 2.5e-3,
    ("encoder", False, "e_ss", 1): 0.1674,
    ("encoder", False, "e_ss", 2): -0.1176,
    ("encoder", False, "rmse", 1): 0.0896,
    ("encoder", False, "rmse", 2): 0.0636,
    ("camera", True, "e_ss", 1): -2.1e-4,
    ("camera", True, "e_ss", 2): -2.5e-4,
    ("camera", True, "rmse", 1): 5.7e-4,
    ("camera", True, "rmse", 2): 3.5e-4,
    ("camera", False, "e_ss", 1): 0.0173,
    ("camera", False, "e_ss", 2): 7.0e-3,
    ("camera", False, "rmse", 1): 0.0112,
    ("camera", False, "rmse", 2): 2.1e-3,
}

#: "Recovery happens after 60 (ms)" (Sec. V, encoder fault)
ENCODER_RECOVERY_DELAY_S = 0.060
