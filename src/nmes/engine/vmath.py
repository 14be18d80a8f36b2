"""Vectorisable double-precision exp, sin, cos, arctan and tanh for the compiled kernels.

numba calls the C library for ``np.exp`` and friends one value at a time, which keeps
LLVM from vectorising a loop over subjects (llvmlite ships without Intel's SVML). The
functions here are branch-free arithmetic (range reduction by Cody-Waite, polynomial or
rational approximation from Cephes, selects instead of branches), so the subject loop
of a batch kernel compiles to AVX-512/AVX2 code. They are accurate to about one unit in
the last place (tests compare them with numpy over wide ranges), so the batch engine
computes the same model as the numpy reference to rounding.

The same source runs under plain Python/numpy for the tests (``bits_to_float`` and
``float_to_bits`` then use ``numpy.view``); under numba they are intrinsic bit casts.
"""

from __future__ import annotations

import numpy as np

LOG2E = 1.4426950408889634
LN2_HI = 6.93145751953125e-1
LN2_LO = 1.42860682030941723212e-6
EXP_HI = 709.782712893384  # log(DBL_MAX): exp overflows to +inf above
EXP_LO = -745.2  # exp underflows to 0 below (subnormal results in between)
PIO4 = 0.7853981633974483
FOPI = 1.2732395447351628  # 4 / pi
DP1 = 7.853981554508209228515625e-1  # pi/4 split in three parts (Cephes sin.c)
DP2 = 7.94662735614792836714e-9
DP3 = 3.06161699786838294307e-17
T3P8 = 2.41421356237309504880  # tan(3 pi / 8)
MOREBITS = 6.123233995736765886130e-17
PIO2 = 1.5707963267948966
INF = float("inf")
# x + SHIFT rounds x (|x| < 2^51) to an integer held in the low bits of the sum's
# mantissa: float_to_bits(x + SHIFT) - SHIFT_BITS is that integer as int64. AVX2 has no
# vector conversion between double and int64 (LLVM splits np.int64(x) into four scalar
# conversions); this takes one add and integer arithmetic, which it has.
SHIFT = 6755399441055744.0  # 1.5 * 2^52
SHIFT_BITS = 0x4338000000000000

# 1/k! for the exp polynomial on |r| <= ln2/2 (degree 13: truncation < 5e-18 relative).
_C = [1.0 / float(np.prod(np.arange(1, k + 1))) for k in range(14)]
(E0, E1, E2, E3, E4, E5, E6, E7, E8, E9, E10, E11, E12, E13) = _C

# Cephes sin/cos coefficients on [-pi/4, pi/4].
S0, S1, S2, S3, S4, S5 = (
    1.58962301576546568060e-10, -2.50507477628578072866e-8, 2.75573136213857245213e-6,
    -1.98412698295895385996e-4, 8.33333333332211858878e-3, -1.66666666666666307295e-1,
)  # fmt: skip
C0, C1, C2, C3, C4, C5 = (
    -1.13585365213876817300e-11, 2.08757008419747316778e-9, -2.75573141792967388112e-7,
    2.48015872888517045348e-5, -1.38888888888730564116e-3, 4.16666666666665929218e-2,
)  # fmt: skip
# Cephes atan rational approximation.
P0, P1, P2, P3, P4 = (
    -8.750608600031904122785e-1, -1.615753718733365076637e1, -7.500855792314704667340e1,
    -1.228866684490136173410e2, -6.485021904942025371773e1,
)  # fmt: skip
Q0, Q1, Q2, Q3, Q4 = (
    2.485846490142306297962e1, 1.650270098316988542046e2, 4.328810604912902668951e2,
    4.853903996359136964868e2, 1.945506571482613964425e2,
)  # fmt: skip
# Cephes tanh rational approximation for |x| <= 0.625.
TP0, TP1, TP2 = -9.64399179425052238628e-1, -9.92877231001918586564e1, -1.61468768441708447952e3
TQ0, TQ1, TQ2 = 1.12811678491632931402e2, 2.23548839060100448583e3, 4.84406305325125486048e3


def bits_to_float(i):
    """Reinterpret int64 bits as float64 (numpy reference version)."""
    return np.asarray(i, dtype=np.int64).view(np.float64)


def float_to_bits(x):
    """Reinterpret float64 bits as int64 (numpy reference version)."""
    return np.asarray(x, dtype=np.float64).view(np.int64)


def pow2(k):
    """2^k for an integral float k in [-1022, 1023], exactly."""
    return bits_to_float((float_to_bits(k + SHIFT) - (SHIFT_BITS - 1023)) << 52)


def exp(x):
    """e^x, about 1 ulp (subnormal results to within a few ulp); inf, 0 and NaN as numpy."""
    xc = x if x > EXP_LO else EXP_LO
    xc = xc if xc < EXP_HI else EXP_HI
    k = (xc * LOG2E + SHIFT) - SHIFT  # the integer nearest x / ln 2
    r = (xc - k * LN2_HI) - k * LN2_LO
    # Estrin's scheme: the same degree-13 polynomial in four levels of FMA instead of
    # thirteen (the latency of a single trial's RK4 stage is a chain of exps)
    r2 = r * r
    r4 = r2 * r2
    r8 = r4 * r4
    q0 = (E0 + E1 * r) + (E2 + E3 * r) * r2
    q1 = (E4 + E5 * r) + (E6 + E7 * r) * r2
    q2 = (E8 + E9 * r) + (E10 + E11 * r) * r2
    q3 = E12 + E13 * r
    p = (q0 + q1 * r4) + (q2 + q3 * r4) * r8
    # 2^k as 2^(k>>1) * 2^(k - k>>1): both factors are normal for k in [-1075, 1024].
    k1 = np.floor(0.5 * k)
    out = p * pow2(k1) * pow2(k - k1)
    out = INF if x > EXP_HI else out
    out = 0.0 if x < EXP_LO else out
    return x if x != x else out


def _octant(a):
    """The reduction of Cephes sin.c / cos.c for a >= 0: (j, sin z, cos z), where j is
    the even octant count nearest a / (pi/4) from above (int64) and z = a - j pi/4 in
    [-pi/4, pi/4] (pi/4 in three parts); :func:`sin` and :func:`cos` pick and sign."""
    j = np.floor(a * FOPI)
    j = j + (j - 2.0 * np.floor(0.5 * j))  # j + (j & 1)
    ji = float_to_bits(j + SHIFT) - SHIFT_BITS
    z = ((a - j * DP1) - j * DP2) - j * DP3
    zz = z * z
    ps = z + z * zz * (((((S0 * zz + S1) * zz + S2) * zz + S3) * zz + S4) * zz + S5)
    pc = 1.0 - 0.5 * zz + zz * zz * (((((C0 * zz + C1) * zz + C2) * zz + C3) * zz + C4)
                                    * zz + C5)
    return ji, ps, pc


def sin(x):
    """sin x (Cephes sin.c reduction by pi/4), about 1 ulp for |x| < 1e8."""
    sign = -1.0 if x < 0.0 else 1.0
    ji, ps, pc = _octant(x * sign)
    sign = -sign if (ji & 4) != 0 else sign
    ji = ji & 3
    y = pc if (ji == 1 or ji == 2) else ps
    return sign * y


def cos(x):
    """cos x (Cephes cos.c reduction by pi/4), about 1 ulp for |x| < 1e8."""
    # |x| as sin forms it, so that a sine and cosine of one argument share the reduction
    ji, ps, pc = _octant(x * (-1.0 if x < 0.0 else 1.0))
    ji = ji & 7
    sign = -1.0 if ji > 3 else 1.0
    ji = ji - 4 if ji > 3 else ji
    sign = -sign if ji > 1 else sign
    y = ps if (ji == 1 or ji == 2) else pc
    return sign * y


def arctan(x):
    """arctan x (Cephes atan.c), about 1 ulp."""
    sign = -1.0 if x < 0.0 else 1.0
    a = x * sign
    big = a > T3P8
    mid = a > 0.66
    # Reduced argument -1/a, (a - 1)/(a + 1) or a, and offset, chosen with selects: one
    # division of the selected numerator and denominator (a / 1 = a exactly).
    xr = ((-1.0 if big else (a - 1.0 if mid else a))
          / (a if big else (a + 1.0 if mid else 1.0)))
    y = PIO2 if big else (PIO4 if mid else 0.0)
    extra = MOREBITS if big else (0.5 * MOREBITS if mid else 0.0)
    z = xr * xr
    num = (((P0 * z + P1) * z + P2) * z + P3) * z + P4
    den = ((((z + Q0) * z + Q1) * z + Q2) * z + Q3) * z + Q4
    r = y + (xr * z * num / den + xr + extra)
    return sign * r


def tanh(x):
    """tanh x (Cephes tanh.c): rational for |x| <= 0.625, 1 - 2/(e^(2|x|) + 1) beyond."""
    a = x if x >= 0.0 else -x
    e = exp(2.0 * a)
    z = x * x
    large = a > 0.625
    # one division of the selected numerator and denominator: 2 / (e + 1) for the large
    # form, the rational term for the small one (the same quotients as two divisions)
    r = ((2.0 if large else x * z * ((TP0 * z + TP1) * z + TP2))
         / (e + 1.0 if large else ((z + TQ0) * z + TQ1) * z + TQ2))
    big = 1.0 - r
    big = big if x >= 0.0 else -big
    out = big if large else x + r
    return x if x != x else out
