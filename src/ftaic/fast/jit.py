"""The decorator of the compiled loop's allocation-free code.

``hot`` = ``numba.njit(cache=True, _nrt=False)``: compiled without numba's reference-counted
runtime. Functions under it never allocate (the caller owns every array) and never return an
array, so no reference count is needed; with it, numba emitted an atomic incref/decref for
every array passed, unpacked or viewed, which took over half of a step (perf: the two
instructions of NRT incref/decref held 52 % of the samples of a 20 s run). ``_nrt`` is a
documented-in-source but private numba option; numba refuses to compile an allocation under
it, so a mistake fails loudly at compile time, never silently. Functions that allocate
(``run_trial``'s buffers, the step API) stay ordinary ``njit`` and call these.
"""

from __future__ import annotations

from numba import njit

hot = njit(cache=True, _nrt=False)  # type: ignore[call-overload]
