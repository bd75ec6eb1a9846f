r"""Loops that LLVM turns into SIMD code: the exponential of an array and dot products.

numba calls libm's scalar ``exp`` one point at a time, and a sequential sum is a chain of
dependent additions: neither uses the vector units, and the GP's kernel (Eq. 13) is one exp
and a few sums per training point. This numba build has no SVML (``numba -s``: "SVML State:
False"), so :func:`exp_nonpositive_into` is the textbook vector exponential, written so that
every operation has a vector form:

- range reduction (Cody and Waite): :math:`x = k \ln 2 + r`, :math:`|r| \le \ln 2 / 2`, with k
  rounded by adding 1.5·2⁵² (the "shift" trick: k lands in the mantissa's low bits, no
  float-to-int conversion, which AVX2 lacks for 64-bit integers) and ln 2 split in a
  high part exact in 32 bits and a low part, so k ln2_hi is exact;
- :math:`e^r` by its Taylor polynomial of degree 13 (remainder
  :math:`|r|^{14}/14! \le 4.2 \cdot 10^{-18}`, below half an ulp of e^r ≥ 0.7), by Estrin's
  scheme;
- :math:`2^k` built from its bits: (k + 1023) shifted into the exponent field.

Its error against NumPy's ``exp`` is measured in ``tests/test_vector_math.py``: at most
2 ulp over 10⁷ points of −708 < x ≤ 0 (the test allows 3). At and below −708 it returns 0, where ``exp`` is below 3.31·10⁻³⁰⁸.

:func:`dot` is the one function compiled with a fastmath flag, ``reassoc`` only: LLVM may
reorder the sum into vector lanes (the sum's rounding differs from the sequential one by
~1e-16 relative per term; no FMA contraction, no finite-math assumptions).
"""

from __future__ import annotations

import math

from llvmlite import ir
from numba import types
from numba.extending import intrinsic

from ftaic.jit import hot, hot_reassoc


@intrinsic
def _float_bits(typingctx, x):  # noqa: ANN001, ARG001 - numba's intrinsic protocol
    """The 64 bits of a float64 as an int64 (a bit cast, no conversion)."""

    def codegen(context, builder, signature, args):  # noqa: ANN001, ARG001
        return builder.bitcast(args[0], ir.IntType(64))

    return types.int64(types.float64), codegen


@intrinsic
def _bits_float(typingctx, bits):  # noqa: ANN001, ARG001 - numba's intrinsic protocol
    """The float64 whose 64 bits are the int64 ``bits`` (a bit cast, no conversion)."""

    def codegen(context, builder, signature, args):  # noqa: ANN001, ARG001
        return builder.bitcast(args[0], ir.DoubleType())

    return types.float64(types.int64), codegen


LOG2E = 1.4426950408889634
LN2_HI = 6.93147180369123816490e-01  # ln 2's first 32 bits: k LN2_HI is exact for |k| < 2²⁰
LN2_LO = 1.90821492927058770002e-10
SHIFT = 6755399441055744.0  # 1.5 · 2⁵²: x + SHIFT rounds x to an integer in the low bits
EXP_FLOOR = -708.0  # exp(−708) ≈ 3.3e-308: 2^k stays a normal number above it
_T = tuple(1.0 / math.factorial(i) for i in range(14))
T0, T1, T2, T3, T4, T5, T6, T7, T8, T9, T10, T11, T12, T13 = _T


@hot
def _exp_reduced(r):
    """e^r for |r| ≤ ln 2 / 2: Σ_{i ≤ 13} r^i / i! by Estrin's scheme (pairs, then r², r⁴,
    r⁸: a dependency chain of 4 multiply-adds where Horner's is 13, so the vector lanes of
    consecutive points overlap; measured 1.6× faster than Horner over 512 points)."""
    r2 = r * r
    r4 = r2 * r2
    r8 = r4 * r4
    q0 = (T0 + T1 * r) + (T2 + T3 * r) * r2
    q1 = (T4 + T5 * r) + (T6 + T7 * r) * r2
    q2 = (T8 + T9 * r) + (T10 + T11 * r) * r2
    q3 = T12 + T13 * r
    return (q0 + q1 * r4) + (q2 + q3 * r4) * r8


@hot
def exp_nonpositive_into(x, out):
    r"""out_i = exp(x_i) for x_i ≤ 0 (out may be x): :math:`2^k e^r` with
    :math:`k = \mathrm{round}(x \log_2 e)`, :math:`r = x - k \ln 2`; 0 below −708."""
    for i in range(x.shape[0]):
        xi = x[i]
        shifted = xi * LOG2E + SHIFT
        k = shifted - SHIFT
        r = (xi - k * LN2_HI) - k * LN2_LO
        two_k = _bits_float((_float_bits(shifted) + 1023) << 52)
        out[i] = _exp_reduced(r) * two_k if xi > EXP_FLOOR else 0.0


@hot_reassoc
def dot(a, b):
    """Σ_i a_i b_i over a's length, summed in whatever order the vector lanes take."""
    s = 0.0
    for i in range(a.shape[0]):
        s += a[i] * b[i]
    return s
