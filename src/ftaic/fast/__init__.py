"""The compiled fast path: the whole closed loop in numba, one trial per call, batched.

The readable NumPy path (:mod:`ftaic.sim.reference_loop`) stays the reference; tests hold the
two equal, equation by equation (``tests/equivalence``) and run by run
(``tests/test_fast_path.py``). The layout of the package: docs/architecture.md.
"""
