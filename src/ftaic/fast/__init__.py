"""The compiled fast path: the whole closed loop in numba, one trial per call, batched.

The readable NumPy path (:mod:`ftaic.sim.closed_loop`) stays the reference; tests hold the
two equal (trajectories to 1e-9, the same alarms, isolations and recoveries).
"""
