"""Model-based baselines the active-inference controller is compared against (UKF + χ² NIS)."""
