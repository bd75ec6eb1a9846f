"""The decorators of the compiled loop.

``hot`` = ``numba.njit(cache=True, _nrt=False)``: the equations and decisions, compiled
without numba's reference-counted runtime. Functions under it never
allocate (the caller owns every array) and never return an array, so no reference count is
needed; with it, numba emitted an atomic incref/decref for every array passed, unpacked or
viewed, which took over half of a step (perf: the two instructions of NRT incref/decref held
52 % of the samples of a 20 s run). ``_nrt`` is a documented-in-source but private numba
option; numba refuses to compile an allocation under it, so a mistake fails loudly at compile
time, never silently. They can be called from Python too (the reference path calls the
shared decisions, the tests call every equation). ``hot_loop`` is the same without a Python
entry point, for the functions that take the whole loop model (its wrapper alone would cost
seconds of compile time).

``inlined`` = ``numba.njit(inline="always")``: the loop's orchestration (the step's sequence
of calls) is inlined where it is called. Each separately compiled function links and
re-optimises the machine code of everything it calls, so a deep call tree made LLVM optimise
the whole loop once per level (142 s of compile time, measured with numba's compile events);
inlined, the loop is optimised once.

``hot_reassoc`` is ``hot`` allowing LLVM to reassociate floating-point sums (the GP's dot
products), so they run in vector lanes.

Functions that allocate (a trial's work space, the step API) stay ordinary ``njit``.
"""

from __future__ import annotations

from numba import njit

hot = njit(cache=True, _nrt=False)  # type: ignore[call-overload]
hot_loop = njit(cache=True, _nrt=False, no_cpython_wrapper=True)  # type: ignore[call-overload]
inlined = njit(inline="always")
#: the one fastmath flag in the loop, ``reassoc`` for a sum LLVM may split into vector lanes
#: (:func:`ftaic.fast.vector_math.dot`); no contraction, no finite-math assumptions
hot_reassoc = njit(cache=True, _nrt=False, fastmath={"reassoc"})  # type: ignore[call-overload]
