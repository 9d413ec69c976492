"""Minimax coefficients of the exp and ln polynomials in src/math.rs.

Lawson's algorithm (iteratively reweighted least squares) on Chebyshev nodes,
weighted for relative error, then the f32 evaluation exactly as src/math.rs
does it, measured in ulp against f64 over the ranges the tests use.
Needs numpy: `python3 tools/fit_poly.py`.
"""
import math

import numpy as np

F32 = np.float32
EPS = float(np.finfo(F32).eps)


def lawson(x, g, w, degree, iters=3000):
    v = np.vander(x, degree + 1)
    u = np.ones_like(x) / len(x)
    for _ in range(iters):
        ww = np.sqrt(u) * w
        c, *_ = np.linalg.lstsq(v * ww[:, None], g * ww, rcond=None)
        e = np.abs((v @ c - g) * w)
        u = u * e
        u /= u.sum()
    return [F32(c_) for c_ in c]


def horner(p, x):
    acc = np.full_like(x, p[0])
    for c in p[1:]:
        acc = (acc * x + c).astype(F32)
    return acc


def fast_exp(x, p):
    x = np.clip(x, F32(-87), F32(88)).astype(F32)
    shifted = (x * F32(math.log2(math.e)) + F32(12582912.0)).astype(F32)
    n = (shifted - F32(12582912.0)).astype(F32)
    r = (x - n * F32(0.693_359_4)).astype(F32)
    r = (r - n * F32(-2.121_944_4e-4)).astype(F32)
    y = ((horner(p, r) * (r * r).astype(F32)).astype(F32) + r).astype(F32) + F32(1)
    return (y.astype(F32) * np.ldexp(F32(1), n.astype(np.int32)).astype(F32)).astype(F32)


def fast_ln(x, q):
    shifted = (x.astype(F32).view(np.uint32) - np.uint32(0x3F3504F3)).astype(np.uint32)
    e = (shifted.view(np.int32) >> 23).astype(F32)
    m = ((shifted & np.uint32(0x007FFFFF)) + np.uint32(0x3F3504F3)).astype(np.uint32)
    m = (m.view(F32) - F32(1)).astype(F32)
    z = (m * m).astype(F32)
    y = ((horner(q, m) * m).astype(F32) * z).astype(F32)
    y = ((y - (F32(0.5) * z).astype(F32)).astype(F32) + m).astype(F32)
    return (y + (e * F32(math.log(2))).astype(F32)).astype(F32)


def main():
    a = math.log(2) / 2 * 1.0001
    r = np.cos(np.linspace(0, np.pi, 4001)) * a
    r = r[np.abs(r) > 1e-6]
    p = lawson(r, (np.expm1(r) - r) / r**2, r**2 / np.exp(r), 4)
    xs = np.linspace(-87, 88, 2_000_001).astype(F32)
    exact = np.exp(xs.astype(np.float64))
    ulp = np.abs(fast_exp(xs, p).astype(np.float64) - exact) / (EPS * exact)
    print("EXP_POLY", [float(c) for c in p], f"max {ulp.max():.3f} ulp")

    lo, hi = math.sqrt(0.5) - 1, math.sqrt(2) - 1
    m = (lo + hi) / 2 + (hi - lo) / 2 * np.cos(np.linspace(0, np.pi, 6001))
    m = m[np.abs(m) > 1e-5]
    g = (np.log1p(m) - m + 0.5 * m * m) / m**3
    q = lawson(m, g, np.abs(m) ** 3 / np.maximum(np.abs(np.log1p(m)), 1e-7), 6)
    i = np.arange(1, 200_001)
    xs = np.concatenate(
        [np.power(10.0, -30 + 60 * i / 200_000), 1 + 3 * i / 200_000, np.linspace(0.5, 2, 400_001)]
    ).astype(F32)
    exact = np.log(xs.astype(np.float64))
    err = np.abs(fast_ln(xs, q).astype(np.float64) - exact)
    ulp = np.where(err > 1e-7, err / (EPS * np.maximum(np.abs(exact), 1e-38)), 0)
    print("LN_POLY", [float(c) for c in q], f"max {ulp.max():.3f} ulp beyond 1e-7 absolute")


if __name__ == "__main__":
    main()
