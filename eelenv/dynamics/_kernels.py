"""Compiled (numba) kernels of the nonlinear mode's per-step work, column by column.

The ETD2RK step's definition is :func:`eelenv.dynamics.step_model.etd2rk` (the NumPy
products of :mod:`eelenv.dynamics.nonlinear` fold it into two matrices per sub-step, as
:func:`etd2rk` here does; numba cannot run the shared source, so this is its compiled
copy), and :meth:`eelenv.dynamics.task.TaskDynamics.inadmissibility` (the seabed and
crossing test) defines :func:`inadmissibility`; these kernels compute the same things
for a few columns at a time,
where NumPy's cost is its per-call overhead (a dozen array operations per sub-step
on arrays of 25 numbers) rather than arithmetic. Each column is computed alone, so a
column's result does not depend on its batch; the products are summed in another
order than BLAS sums them, so results agree with the NumPy forms to rounding
(tests/dynamics/test_kernels.py), not bit for bit.

This module imports numba; :func:`eelenv.dynamics.nonlinear.kernels` imports it only
when a kernel is asked for and returns None when numba is not installed (the NumPy
forms are then used, and the propagator's ``backend`` says so). The kernels are
compiled on first use and cached on disk by numba (its own cache, next to this file
or in the user's cache folder).
"""

from __future__ import annotations

import math

import numba
import numpy as np

__all__ = ["BLOCK", "NUMBA_VERSION", "column_step", "etd2rk", "etd2rk_controlled",
           "inadmissibility", "measures", "pack_column_step"]

NUMBA_VERSION = numba.__version__


def _jit(fn):  # noqa: ANN001, ANN202
    """Compiled, cached on disk where numba finds a writable place; compiled in each
    process where it does not (a read-only install without a user cache folder)."""
    try:
        return numba.njit(cache=True, nogil=True)(fn)
    except RuntimeError:  # numba: "cannot cache function ...: no locator available"
        return numba.njit(nogil=True)(fn)


@_jit
def _check(x, QdM, d, out):  # pragma: no cover
    """Shapes the kernels rely on (they index without bounds checks)."""
    n, N = x.shape
    if QdM.shape[0] != n + 1 or QdM.shape[1] != N or out.shape[0] != n or out.shape[1] != N:
        raise ValueError("shapes: x (n, N), QdM (n + 1, N) and out (n, N) must agree")
    if d.shape[0] != N and d.shape[0] != 1:
        raise ValueError("d must have N entries or one")


#: Columns stepped together by :func:`_block` (each matrix entry read once for all
#: four; a column's sums are those of :func:`_column`, term by term in the same order).
BLOCK = 4


@_jit
def etd2rk(x, QdM, d, theta0, S1T, S2T, count, c1, c2, out, err):  # pragma: no cover
    """One step of ``count`` ETD2RK sub-steps per column (NonlinearPropagator's
    ``_advance_level``): δθ ``x`` (n, N), ∫₀^σ δM ``QdM`` (n + 1, N), ``d`` (N,) or
    (1,), θ₀ (n + 1,), S1ᵀ (2m + 2, 2m) and S2ᵀ (3m, m) with m = n + 1 (transposed:
    the products run as sums of columns, which vectorise without reordering a sum);
    writes δθ₊ into ``out`` (n, N) and, if ``err`` has N entries, the largest
    |φ₊ − a| per column (NaN if any is NaN, as NumPy's max). Columns go by blocks of
    :data:`BLOCK` (the rest one by one), each computed exactly as alone."""
    _check(x, QdM, d, out)
    n, N = x.shape
    want = err.shape[0] == N
    w = _work(n)
    cols = np.arange(N)
    full = N - N % BLOCK
    for s in range(0, full, BLOCK):
        _block(x, QdM, d, cols[s:s + BLOCK], theta0, S1T, S2T, count, c1, c2, want, False,
               0.0, w)
        for b in range(BLOCK):
            for i in range(n):
                out[i, s + b] = w[5][b, i]
            if want:
                err[s + b] = w[4][b]
    for c in range(full, N):
        e = _column(x, QdM, c, d, theta0, S1T, S2T, count, c1, c2, want, False, 0.0, w)
        for i in range(n):
            out[i, c] = w[5][0, i]
        if want:
            err[c] = e


@_jit
def etd2rk_controlled(x, QdM, d, theta0, S1Ts, S2Ts, counts, tol, c1, c2, out, err,
                      levels):  # pragma: no cover
    """:func:`etd2rk` with the error control of NonlinearPropagator.advance: each
    column is stepped with level 0's ``counts[0]`` sub-steps and, while its largest
    correction exceeds ``tol`` (or is NaN), again from its start with the next level's
    (S1Ts[l], S2Ts[l], counts[l]), up to the last level. Writes δθ₊, the accepted
    level's largest correction ``err`` (N,) and the level ``levels`` (N,) per column.

    The columns still open at a level are stepped together, by blocks of
    :data:`BLOCK`; below the last level a step stops at the first sub-step where every
    column of its block is over ``tol`` (the level is rejected whatever follows, so
    each column gets the result it would get alone and stepped in full)."""
    _check(x, QdM, d, out)
    if err.shape[0] != x.shape[1] or levels.shape[0] != x.shape[1]:
        raise ValueError("err and levels must have N entries")
    n, N = x.shape
    w = _work(n)
    top = counts.shape[0] - 1
    active, nxt = np.arange(N), np.empty(N, dtype=np.int64)
    na, lev = N, 0
    while na > 0:
        nn = 0
        full = na - na % BLOCK
        last = lev == top
        for s in range(0, full, BLOCK):
            stopped = _block(x, QdM, d, active[s:s + BLOCK], theta0, S1Ts[lev], S2Ts[lev],
                             counts[lev], c1, c2, True, not last, tol, w)
            for b in range(BLOCK):
                c = active[s + b]
                e = w[4][b]
                if not stopped and (e <= tol or last):
                    for i in range(n):
                        out[i, c] = w[5][b, i]
                    err[c] = e
                    levels[c] = lev
                else:
                    nxt[nn] = c
                    nn += 1
        for s in range(full, na):
            c = active[s]
            e = _column(x, QdM, c, d, theta0, S1Ts[lev], S2Ts[lev], counts[lev], c1, c2,
                        True, not last, tol, w)
            if e <= tol or last:
                for i in range(n):
                    out[i, c] = w[5][0, i]
                err[c] = e
                levels[c] = lev
            else:
                nxt[nn] = c
                nn += 1
        active, nxt = nxt, active
        na = nn
        lev += 1


@_jit
def _work(n):  # pragma: no cover
    """Scratch of one kernel call: a block's [φ; g; 1; d] (Z), [a; r; g(a) − g(φ)]
    (Z2), θ₀ − QδM (shift), c₂(1 + d), largest corrections and results by column."""
    m = n + 1
    return (np.zeros((BLOCK, 2 * m + 2)), np.zeros((BLOCK, 3 * m)), np.zeros((BLOCK, m)),
            np.zeros(BLOCK), np.zeros(BLOCK), np.zeros((BLOCK, n)))


@_jit
def _start(x, QdM, d, c, theta0, c2, Z, shift, b):  # pragma: no cover
    """Row ``b`` of the scratch for column ``c``: φ = δθ + QδM (φ(0) = 0), the
    constant 1 and d, θ₀ − QδM; returns c₂(1 + d)."""
    m = x.shape[0] + 1
    dc = d[c] if d.shape[0] > 1 else d[0]
    for i in range(m):
        shift[b, i] = theta0[i] - QdM[i, c]
    Z[b, 0] = 0.0
    for i in range(1, m):
        Z[b, i] = x[i - 1, c] + QdM[i, c]
    Z[b, 2 * m] = 1.0
    Z[b, 2 * m + 1] = dc
    return c2 * (1.0 + dc)


@_jit
def _largest(Z, Z2, b, m, em):  # pragma: no cover
    """max(em, |φ₊ − a|) over row ``b`` (NaN stays NaN, as NumPy's max)."""
    if em == em:
        for r in range(m):
            e = abs(Z[b, r] - Z2[b, r])
            if e > em or e != e:
                em = e
                if e != e:
                    break
    return em


@_jit
def _block(x, QdM, d, cols, theta0, S1T, S2T, count, c1, c2, want, stop, tol,
           w):  # pragma: no cover
    """Columns ``cols`` (:data:`BLOCK` of them) of :func:`etd2rk` into the rows of
    ``w[5]`` (BLOCK × n), their largest corrections into ``w[4]`` (0 unless ``want``). With
    ``stop``, returns True (results unset) at the first sub-step after which every
    column's correction so far exceeds ``tol`` (or is NaN).

    The products skip the entries that are zero by construction (S1's r-rows against
    g, 1 and d; S2's identity block is added), in the order of :func:`_column`'s sums,
    so each column equals :func:`_column`'s result bit for bit. S2's three blocks are
    three loops (a's terms, the identity's one term per row, the correction's terms:
    each row's sum in the order of j), not one loop over j with a branch, which the
    compiler does not vectorise (a sub-step's S2 product 0.43 → 0.31 µs)."""
    n = x.shape[0]
    m = n + 1
    Z, Z2, shift, c2d, emax = w[0], w[1], w[2], w[3], w[4]
    for b in range(BLOCK):
        c2d[b] = _start(x, QdM, d, cols[b], theta0, c2, Z, shift, b)
        emax[b] = 0.0
    for _ in range(count):
        for b in range(BLOCK):  # g(φ)
            cd = c2d[b]
            for i in range(m):
                cs = math.cos(Z[b, i] + shift[b, i])
                Z[b, m + i] = (cs * cd + c1) * cs
        for b in range(BLOCK):  # [a; r] = S1 Z
            for r in range(2 * m):
                Z2[b, r] = 0.0
        for j in range(2 * m + 2):
            z0, z1, z2, z3 = Z[0, j], Z[1, j], Z[2, j], Z[3, j]
            for r in range(2 * m if j < m else m):
                s = S1T[j, r]
                Z2[0, r] += s * z0
                Z2[1, r] += s * z1
                Z2[2, r] += s * z2
                Z2[3, r] += s * z3
        for b in range(BLOCK):  # g(a) − g(φ)
            cd = c2d[b]
            for i in range(m):
                cs = math.cos(Z2[b, i] + shift[b, i])
                Z2[b, 2 * m + i] = (cs * cd + c1) * cs - Z[b, m + i]
        for b in range(BLOCK):  # φ₊ = S2 [a; r; g(a) − g(φ)]
            for r in range(m):
                Z[b, r] = 0.0
        for j in range(m):
            _axpy4(Z, Z2, S2T, j, m)
        for b in range(BLOCK):  # the identity block: row r's term m + r, in order
            for r in range(m):
                Z[b, r] += Z2[b, m + r]
        for j in range(2 * m, 3 * m):
            _axpy4(Z, Z2, S2T, j, m)
        if want:
            over = True
            for b in range(BLOCK):
                emax[b] = _largest(Z, Z2, b, m, emax[b])
                if emax[b] <= tol:
                    over = False
            if stop and over:
                return True
    for b in range(BLOCK):
        c = cols[b]
        for i in range(n):
            w[5][b, i] = Z[b, i + 1] - QdM[i + 1, c]
    return False


@_jit
def _axpy4(Z, Z2, S2T, j, m):  # pragma: no cover
    """Rows 0…3 of Z[:, :m] += S2ᵀ[j] · Z2[:, j] (one term of φ₊'s sum per column)."""
    z0, z1, z2, z3 = Z2[0, j], Z2[1, j], Z2[2, j], Z2[3, j]
    for r in range(m):
        s = S2T[j, r]
        Z[0, r] += s * z0
        Z[1, r] += s * z1
        Z[2, r] += s * z2
        Z[3, r] += s * z3


@_jit
def _gemv(acc, z, MT, lo, hi, rows):  # pragma: no cover
    """acc[0, r] += MT[j, r]·z[0, j] for j = lo … hi − 1 in that order, r < ``rows``.

    Four j at a time in one pass over r, each term added in turn (the sum and its
    rounding are those of one j at a time: bit for bit), so that acc is loaded and
    stored once per four terms (a sub-step's products 0.47 → 0.29 µs)."""
    j = lo
    while j + 4 <= hi:
        z0, z1, z2, z3 = z[0, j], z[0, j + 1], z[0, j + 2], z[0, j + 3]
        for r in range(rows):
            acc[0, r] = (((acc[0, r] + MT[j, r] * z0) + MT[j + 1, r] * z1)
                         + MT[j + 2, r] * z2) + MT[j + 3, r] * z3
        j += 4
    while j < hi:
        zj = z[0, j]
        for r in range(rows):
            acc[0, r] += MT[j, r] * zj
        j += 1


@_jit
def _column(x, QdM, c, d, theta0, S1T, S2T, count, c1, c2, want, stop, tol,
            w):  # pragma: no cover
    """Column ``c`` of :func:`etd2rk` into row 0 of ``w[5]``, as :func:`_block` with one
    column; returns its largest correction (0 unless ``want``). With ``stop``, returns
    at the first sub-step whose correction so far exceeds ``tol`` (or is NaN), the
    result unset."""
    n = x.shape[0]
    m = n + 1
    Z, Z2, shift = w[0], w[1], w[2]
    c2d = _start(x, QdM, d, c, theta0, c2, Z, shift, 0)
    emax = 0.0
    for _ in range(count):
        for i in range(m):  # g(φ)
            cs = math.cos(Z[0, i] + shift[0, i])
            Z[0, m + i] = (cs * c2d + c1) * cs
        for r in range(2 * m):  # [a; r] = S1 Z
            Z2[0, r] = 0.0
        _gemv(Z2, Z, S1T, 0, m, 2 * m)
        _gemv(Z2, Z, S1T, m, 2 * m + 2, m)
        for i in range(m):  # g(a) − g(φ)
            cs = math.cos(Z2[0, i] + shift[0, i])
            Z2[0, 2 * m + i] = (cs * c2d + c1) * cs - Z[0, m + i]
        for r in range(m):  # φ₊ = S2 [a; r; g(a) − g(φ)], as in _block
            Z[0, r] = 0.0
        _gemv(Z, Z2, S2T, 0, m, m)
        for r in range(m):
            Z[0, r] += Z2[0, m + r]
        _gemv(Z, Z2, S2T, 2 * m, 3 * m, m)
        if want:
            emax = _largest(Z, Z2, 0, m, emax)
            if stop and not emax <= tol:
                return emax
    for i in range(n):
        w[5][0, i] = Z[0, i + 1] - QdM[i + 1, c]
    return emax


@_jit
def inadmissibility(X, theta0_inner, Qs, q0, base_wide, out):  # pragma: no cover
    """Task.inadmissibility by rows: ``X`` (N, n) rows of δθ; writes m per row into
    ``out`` (N,): −min yᵢ, raised to at least 1 if two non-adjacent segments of the
    node polyline cross properly (tested when the base is wide, or the row's angle
    range with θ(0) = π/2 is at least π, or is NaN); NaN for a non-finite shape."""
    N, n = X.shape
    if theta0_inner.shape[0] != n or out.shape[0] != N:
        raise ValueError("shapes: X (N, n), theta0_inner (n,) and out (N,) must agree")
    sn, cn = np.empty(n), np.empty(n)
    px, py = np.zeros(n + 1), np.zeros(n + 1)
    for r in range(N):
        lo, hi, nan = _trig(X[r], theta0_inner, sn, cn)
        out[r] = _row_inadmissibility(sn, cn, lo, hi, nan, Qs, q0, base_wide, px, py)


@_jit
def _trig(x, theta0_inner, sn, cn):  # pragma: no cover
    """sin θ and cos θ of θ = θ₀ + δθ on σ_1 … σ_n into ``sn``, ``cn``; returns the
    angle range (lo, hi) with θ(0) = π/2 included, and whether some θ is NaN."""
    lo = hi = 0.5 * math.pi
    nan = False
    for i in range(x.shape[0]):
        t = x[i] + theta0_inner[i]
        sn[i] = math.sin(t)
        cn[i] = math.cos(t)
        if t != t:
            nan = True
        elif t < lo:
            lo = t
        elif t > hi:
            hi = t
    return lo, hi, nan


@_jit
def _row_inadmissibility(sn, cn, lo, hi, nan, Qs, q0, base_wide, px, py):  # pragma: no cover
    """One row of :func:`inadmissibility` from its :func:`_trig`; px, py: scratch of
    n + 1 (the node polyline, p₀ = 0)."""
    n = sn.shape[0]
    px[0] = 0.0
    py[0] = 0.0
    ymin = math.inf
    for i in range(n):
        sy = q0[i]
        sx = 0.0
        for j in range(n):
            sy += Qs[i, j] * sn[j]
            sx += Qs[i, j] * cn[j]
        px[i + 1] = sx
        py[i + 1] = sy
        if sy < ymin or sy != sy:
            ymin = sy
    m = -ymin
    if nan or m != m:
        return math.nan
    if (base_wide or not (hi - lo < math.pi)) and _crosses(px, py, n):
        m = max(m, 1.0)
    return m


@_jit
def _crosses(px, py, n):  # pragma: no cover
    """Whether segments i and j ≥ i + 2 of the polyline p₀ … pₙ cross properly
    (Admissibility.crosses: the bounding boxes first, then the four orientations)."""
    for i in range(n - 2):
        ax, ay = px[i], py[i]
        uxi, uyi = px[i + 1] - ax, py[i + 1] - ay
        xlo_i, xhi_i = min(ax, px[i + 1]), max(ax, px[i + 1])
        ylo_i, yhi_i = min(ay, py[i + 1]), max(ay, py[i + 1])
        for j in range(i + 2, n):
            bx, by = px[j], py[j]
            if max(by, py[j + 1]) - ylo_i < 0.0 or yhi_i - min(by, py[j + 1]) < 0.0:
                continue
            if max(bx, px[j + 1]) - xlo_i < 0.0 or xhi_i - min(bx, px[j + 1]) < 0.0:
                continue
            uxj, uyj = px[j + 1] - bx, py[j + 1] - by
            dx, dy = bx - ax, by - ay
            uu = uxi * uyj - uyi * uxj
            s_ij = uxi * dy - uyi * dx
            s_ji = uyj * dx - uxj * dy
            if s_ij * (s_ij + uu) < 0.0 and s_ji * (s_ji - uu) < 0.0:
                return True
    return False


@_jit
def measures(x, theta0_inner, w_inner, w0, Qs, q0, admissible, base_wide, out):  # pragma: no cover
    """What a nonlinear step reads off one shape δθ₊ ``x`` (n,), into ``out`` (4,):
    Σ wᵢ sin²θᵢ (∫sin²θ, the drag force's integral), the head r(1) = (Σ wᵢ cos θᵢ,
    Σ wᵢ sin θᵢ) (both with the burrow node's w₀: cos(π/2) = 0, sin(π/2) = 1) and, if
    ``admissible``, the inadmissibility (:func:`inadmissibility`; else 0)."""
    if theta0_inner.shape[0] != x.shape[0] or out.shape[0] != 4:
        raise ValueError("shapes: x (n,) as theta0_inner (n,); out (4,)")
    _measure(x, theta0_inner, w_inner, w0, Qs, q0, admissible, base_wide, out, 0)


@_jit
def _measure(x, theta0_inner, w_inner, w0, Qs, q0, admissible, base_wide, out,
             o):  # pragma: no cover
    """:func:`measures` into ``out[o:o + 4]``, unchecked."""
    n = x.shape[0]
    sn, cn = np.empty(n), np.empty(n)
    lo, hi, nan = _trig(x, theta0_inner, sn, cn)
    ssq = w0
    hx = 0.0
    hy = w0
    for i in range(n):
        ssq += w_inner[i] * sn[i] * sn[i]
        hx += w_inner[i] * cn[i]
        hy += w_inner[i] * sn[i]
    out[o] = ssq
    out[o + 1] = hx
    out[o + 2] = hy
    out[o + 3] = 0.0
    if admissible:  # the same sines and cosines: computed once
        out[o + 3] = _row_inadmissibility(sn, cn, lo, hi, nan, Qs, q0, base_wide,
                                          np.zeros(n + 1), np.zeros(n + 1))


def pack_column_step(theta0, S1Ts, S2Ts, counts, tol, c1, c2, theta0_inner, w_inner, w0,
                     Qs, q0, admissible, base_wide):  # noqa: ANN001, ANN201
    """The fixed arguments of :func:`column_step`, packed: a float array (tol, c₁, c₂,
    w₀, then θ₀, S1Ts, S2Ts, θ₀ inner, w inner, Qs, q0, each flattened) and an int array
    (m, levels, n, admissible, base_wide, then the levels' sub-step counts). Two
    arguments instead of fourteen: numba's call costs about 0.05 µs an argument."""
    L, m = counts.shape[0], theta0.shape[0]
    n = theta0_inner.shape[0]
    if (S1Ts.shape != (L, 2 * m + 2, 2 * m) or S2Ts.shape != (L, 3 * m, m)
            or w_inner.shape != (n,) or Qs.shape != (n, n) or q0.shape != (n,) or m != n + 1):
        raise ValueError("pack_column_step: shapes of the step's and the measures' "
                         "arguments do not agree")
    F = np.concatenate([np.array([tol, c1, c2, w0], dtype=np.float64), theta0,
                        S1Ts.ravel(), S2Ts.ravel(), theta0_inner, w_inner, Qs.ravel(), q0])
    ints = np.concatenate([np.array([m, L, n, int(admissible), int(base_wide)]), counts])
    return F, ints.astype(np.int64)


@_jit
def column_step(x, QdM, d, F, ints, out, res):  # pragma: no cover
    """One column's :func:`etd2rk_controlled` step and the :func:`measures` of its δθ₊,
    in one call, with the fixed arguments packed by :func:`pack_column_step`: the same
    numbers bit for bit (the same functions on the same values). ``x`` (n, 1),
    ``out`` (n, 1); writes ``res`` = (largest correction, level, Σwᵢsin²θᵢ, x, y of
    r(1), inadmissibility)."""
    m, L, n = ints[0], ints[1], ints[2]
    o = 4
    theta0 = F[o:o + m]
    o += m
    S1Ts = F[o:o + L * (2 * m + 2) * 2 * m].reshape((L, 2 * m + 2, 2 * m))
    o += L * (2 * m + 2) * 2 * m
    S2Ts = F[o:o + L * 3 * m * m].reshape((L, 3 * m, m))
    o += L * 3 * m * m
    theta0_inner = F[o:o + n]
    w_inner = F[o + n:o + 2 * n]
    Qs = F[o + 2 * n:o + 2 * n + n * n].reshape((n, n))
    q0 = F[o + 2 * n + n * n:o + 3 * n + n * n]
    err, levels = np.empty(1), np.empty(1, dtype=np.int64)
    etd2rk_controlled(x, QdM, d, theta0, S1Ts, S2Ts, ints[5:5 + L], F[0], F[1], F[2], out,
                      err, levels)
    res[0] = err[0]
    res[1] = levels[0]
    _measure(out[:, 0], theta0_inner, w_inner, F[3], Qs, q0, ints[3] != 0, ints[4] != 0,
             res, 2)
