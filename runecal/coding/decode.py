"""Decoding RUNE codes with errors and erasures (section 2.3.3 of [1]), and beyond.

Stages of :func:`decode` (numbered as in the code):

1. Validate: a (43,) int array of symbols ``0..q-1`` read around the ring from an arbitrary
   sector, counter-clockwise as printed, ``-1`` = erasure (unreadable slot). Count erasures
   ``e``; ``e >= d`` cannot be decoded.
2. Algebraic decoding (the paper's path, ``method="algebraic"``):

   * RUNE-129, a generalized BCH code: the 28 known syndromes ``S_i = v(w^(8+i))`` (eq. 10,
     ``w^8..w^35`` are roots of g), erasure locator E(x) (eq. 17), extended Euclid on
     ``x^28`` and ``S(x) E(x)`` (eqs. 15, 18), Chien search for the error locator's roots and
     Forney's formula (eq. 19) for the values. Corrects ``2 t + e <= 28``.
   * RUNE-43: not BCH beyond 3 errors; the 8 Newton equations (eq. 12) that use only known
     syndromes (``i = 1..5`` and the three runs ``w^1..6``, ``w^19..24``, ``w^37..42``) are
     solved over GF(2^14) for the locator, for ``nu = 1..5`` errors. The paper has no erasure
     path for RUNE-43: with ``beyond_paper=False`` erasures are filled with 0, then with 1 (one
     filling has at most ``e/2`` wrong symbols); otherwise words with erasures go to stage 3.

3. Beyond the paper (``method="search"``), only when stage 2 gives up and
   ``DecodeParams.beyond_paper``:

   * RUNE-43: exhaustive nearest-codeword search over all 2^15 codewords, packed as 43-bit
     integers (XOR + popcount on the known positions; ~0.1 ms). Reaches the code's limit
     ``2 t + e <= 12`` (6 errors).
   * RUNE-129: ``2 t + e = 29`` is one past the BCH bound and needs ``e`` odd (so ``e >= 1``).
     (a) ``e = 29``: the codeword agreeing with the 14 known symbols, by linear algebra over
     Z_7 (unique since d = 30). (b) ``t >= 2``: Euclid's last two steps span a one-parameter
     family of locators ``P + c H``; the true ``c`` is the one shared by ``t`` positions
     (:func:`_one_beyond`; it costs about one extra Chien search). (c) ``t = 1, e = 27``: on
     the 16 known positions the punctured code has distance >= 3; its Z_7 syndrome locates the
     error (:func:`_one_error_punctured`). (d) If (a)-(c) find nothing (about 0.3% of words):
     guess the value of one erased symbol (7 tries). With the right guess the word has
     ``2 t + (e - 1) = 28`` and stage 2 decodes it.

4. Accept a codeword only if it is non-constant and its distance ``t`` to the observation on the
   non-erased positions satisfies ``2 t + e <= d - 1`` (and ``t <= max_errors``). Since the
   minimum distance is ``d``, such a codeword is the unique one within that radius, so
   **within capability the decoder never returns a wrong id**. Beyond capability it either
   refuses or returns the codeword within the radius, a miscorrection (rates measured in
   reports/codes.md).
5. Align (section 2.3.4) and report the id, rotation and evidence.

Margin
------
``margin = D2 - D1`` where ``D1 = errors`` is the Hamming distance from the observation to the
decoded codeword and ``D2`` the distance to the nearest *other* codeword (any class, any
rotation, constant words included), both counted on the non-erased positions only.

* ``margin_exact=True``: D2 found by exhaustive search (default for RUNE-43, ~0.05 ms; optional
  for RUNE-129, ~3-6 ms CPU, ``DecodeParams(exact_margin=True)``).
* ``margin_exact=False``: the lower bound ``d - e - 2 D1`` (any other codeword differs from the
  decoded one in >= d positions, >= d - e of them non-erased, so ``D2 >= d - e - D1``). Within
  capability it is >= 1.

References
----------
.. [1] Bergamasco et al., "An Accurate and Robust Artificial Marker based on Cyclic Codes",
   IEEE TPAMI 38(12), 2016, section 2.3.3.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from functools import lru_cache
from typing import TYPE_CHECKING

import numpy as np

from . import align

if TYPE_CHECKING:  # annotations only: codes.py imports this module
    from .codes import CodeFamily

__all__ = ["DecodeParams", "Decoding", "decode", "nearest_codewords"]

N = align.N


@dataclass(frozen=True)
class DecodeParams:
    """Parameters of :func:`decode`.

    Attributes
    ----------
    max_errors : int or None, default None
        Most symbol errors (non-erased positions changed) a decode may correct; None = the
        code's capability (RUNE-43: 6, RUNE-129: 14, less with erasures). Lower it to trade
        recall for fewer false positives on clutter (as AprilTag's hamming limit): every
        accepted correction enlarges the set of random words that decode. A uniformly random
        RUNE-43 word decodes with probability 2.7% at 6 errors, 0.4% at 5, 0.05% at 4;
        RUNE-129: 2.5e-9 at 14 (exact values in reports/codes.md).
    beyond_paper : bool, default True
        Allow stage 3 (search) when the paper's algebraic decoder gives up, reaching the code's
        full capability. Set False to reproduce the paper's decoder exactly (RUNE-43: 5 errors,
        RUNE-129: ``2 t + e <= 28``).
    exact_margin : bool or None, default None
        Compute the exact decision margin by exhaustive search. None = family default
        (RUNE-43 yes, ~0.05 ms; RUNE-129 no: ~3-6 ms CPU and 20 MB of packed codewords on
        first use).
        Set True for RUNE-129 when a caller filters on the margin and can afford the time.
    """

    max_errors: int | None = None
    beyond_paper: bool = True
    exact_margin: bool | None = None

    def __post_init__(self) -> None:
        if self.max_errors is not None and (not isinstance(self.max_errors, int)
                                            or self.max_errors < 0):
            raise ValueError(f"max_errors must be None or an int >= 0, got {self.max_errors!r}")


@dataclass(frozen=True)
class Decoding:
    """Result of decoding one ring of symbols; truthy iff a tag was decoded.

    Attributes
    ----------
    ok : bool
    reason : str
        Why it failed ('' when ok).
    family : str
        ``"rune43"`` / ``"rune129"``.
    id : int
        runecal id (full message index of the canonical codeword); -1 when not ok.
    original_id : int
        Id of the original C++ implementation (:meth:`CodeFamily.original_id`); -1 when not ok.
    rotation : int
        ``observed[j] == canonical[(j + rotation) % 43]`` for non-erased, non-error ``j``:
        observed position ``j`` is printed sector ``(j + rotation) % 43``; -1 when not ok.
    errors : int
        Number of corrected symbols among the non-erased positions (0 when not ok).
    erasures : int
        Number of erased positions (``-1`` in the input).
    corrected : (43,) int64
        The decoded codeword in observed order (erasures filled); a copy of the observation
        (with its -1s) when not ok.
    margin : int
        Decision margin ``D2 - D1`` (see the module docstring); 0 when not ok.
    margin_exact : bool
        True if ``margin`` was computed exactly, False if it is the lower bound ``d - e - 2 D1``.
    method : str
        ``"algebraic"`` (the paper's decoder) or ``"search"`` (beyond it); '' if nothing decoded.
    """

    ok: bool
    reason: str
    family: str
    id: int = -1
    original_id: int = -1
    rotation: int = -1
    errors: int = 0
    erasures: int = 0
    corrected: np.ndarray = field(default_factory=lambda: np.full(N, -1, dtype=np.int64))
    margin: int = 0
    margin_exact: bool = False
    method: str = ""

    def __bool__(self) -> bool:
        return self.ok


# ============================================================================================
# Precomputed tables per family


class _Tables:
    """Syndrome matrices and position logs for one family's algebraic decoder."""

    def __init__(self, fam: CodeFamily):
        F = fam.field
        self.F = F
        self.p, self.m = F.p, F.m
        self.nu = F.n_units
        self.wlog = F.log[fam.root]
        pos = np.arange(N)
        self.xlog = (self.wlog * pos) % self.nu                    # log X_j, X_j = w^j
        self.xinv_log = (-self.wlog * pos) % self.nu               # log X_j^-1
        self.xlog_list = self.xlog.tolist()
        self.D = fam.known_syndromes
        if fam.q == 7:
            # BCH run: the longest run of consecutive known syndromes, w^c .. w^(c+2T-1)
            a, b = max(fam.known_runs, key=lambda r: r[1] - r[0])
            self.c0, self.s = a, b - a + 1
            exps = list(range(a, b + 1))
        else:
            exps = list(range(N))
        self.exps = exps
        # (43, len(exps) * m): digits of w^(e j), so that digits(S_e) = v @ M mod p   [eq. 10]
        M = F.digits[F.exp_table[(self.wlog * np.outer(pos, exps)) % self.nu]]   # (43, E, m)
        self.syn = M.reshape(N, -1).astype(np.float64)     # exact: sums < 43 (p-1)^2
        self.pw = F._pw
        # Evaluation at every X_j^-1 is GF(p)-linear in the coefficients' digits:
        # digits(P(X_j^-1)) = sum_i Mul(w^(-i j)) digits(P_i), Mul(a) the (m, m) matrix of
        # "multiply by a". EV stacks these blocks: (43 m, 43 m), exact in float64 (Chien search
        # and Forney in one matrix product each).
        m = self.m
        mul = np.stack([F._mulmat(F.pow(fam.root, k)) for k in range(N)])     # (43, m, m)
        k_ij = (-np.outer(pos, pos)) % N                                     # (j, i)
        self.ev = mul[k_ij].transpose(0, 2, 1, 3).reshape(N * m, N * m).astype(np.float64)
        self.digits_f = F.digits.astype(np.float64)
        self.exp_arr = F.exp_table

    def eval_xinv(self, coef_logs: list[int]) -> np.ndarray:
        """(43,) int: the polynomial with these log-domain coefficients at every X_j^-1."""
        L = len(coef_logs)
        lc = np.asarray(coef_logs, dtype=np.int64)
        d = self.digits_f[np.where(lc >= 0, self.exp_arr[np.maximum(lc, 0)], 0)]   # (L, m)
        vals = (self.ev[:, :L * self.m] @ d.reshape(-1)) % self.p
        return vals.reshape(N, self.m).astype(np.int64) @ self.pw

    def syndromes(self, v: np.ndarray) -> list[int]:
        """Syndromes ``S_e = v(w^e)`` for ``e`` in ``self.exps`` (v in GF(p))."""
        dg = ((np.asarray(v, dtype=np.float64) @ self.syn) % self.p).astype(np.int64)
        return (dg.reshape(len(self.exps), self.m) @ self.pw).tolist()


@lru_cache(maxsize=None)
def _tables(fam: CodeFamily) -> _Tables:
    return _Tables(fam)


# ============================================================================================
# Polynomials over GF(p^m) in the log domain: lists of logs ``log_gamma`` of the coefficients,
# lowest degree first, -1 for a zero coefficient. Multiplying is adding logs; adding uses the
# Zech table, ``gamma^z + gamma^y = gamma^(z + zech[y - z])``: one lookup per field addition,
# inlined in the loops below (Euclid is the decoder's inner loop).


def _l_trim(a: list[int]) -> list[int]:
    while a and a[-1] < 0:
        a.pop()
    return a


def _l_mul(a: list[int], b: list[int], nu: int, Z, nmax: int | None = None) -> list[int]:
    """``a * b`` (log domain), keeping only the coefficients of degree < nmax (if given)."""
    if not a or not b:
        return []
    n = len(a) + len(b) - 1 if nmax is None else min(nmax, len(a) + len(b) - 1)
    out = [-1] * n
    bb = [(j, y) for j, y in enumerate(b) if y >= 0]
    for i, x in enumerate(a):
        if x < 0 or i >= n:
            continue
        for j, y in bb:
            k = i + j
            if k >= n:
                break
            t = x + y
            z = out[k]
            if z < 0:
                out[k] = t % nu
            else:
                zz = Z[(t - z) % nu]
                out[k] = -1 if zz < 0 else (z + zz) % nu
    return out


def _l_sub(a: list[int], b: list[int], nu: int, Z) -> list[int]:
    """``a - b`` (log domain); ``-y = y + nu/2`` since ``-1 = gamma^(nu/2)`` for odd p."""
    out = list(a) + [-1] * (len(b) - len(a))
    _l_accumulate(out, b, nu // 2, nu, Z)
    return _l_trim(out)


def _l_accumulate(out: list[int], b: list[int], lb: int, nu: int, Z) -> None:
    """``out += gamma^lb b`` in place (log domain, Zech logarithms; ``len(out) >= len(b)``)."""
    for k, y in enumerate(b):
        if y >= 0:
            t = y + lb
            z = out[k]
            if z < 0:
                out[k] = t % nu
            else:
                zz = Z[(t - z) % nu]
                out[k] = -1 if zz < 0 else (z + zz) % nu


def _l_divmod(a: list[int], b: list[int], nu: int, Z) -> tuple[list[int], list[int]]:
    """Quotient and remainder (log domain; ``b`` trimmed and non-zero)."""
    half = nu // 2
    r = list(a)
    db = len(b) - 1
    lb = b[-1]
    q = [-1] * max(len(a) - db, 0)
    bb = [(i, y) for i, y in enumerate(b[:-1]) if y >= 0]
    for sh in range(len(a) - len(b), -1, -1):
        c = r[sh + db]
        if c >= 0:
            qc = (c - lb) % nu
            q[sh] = qc
            nq = qc + half                                   # log(-q_sh)
            for i, y in bb:
                t = nq + y
                k = sh + i
                z = r[k]
                if z < 0:
                    r[k] = t % nu
                else:
                    zz = Z[(t - z) % nu]
                    r[k] = -1 if zz < 0 else (z + zz) % nu
            r[sh + db] = -1
    return _l_trim(q), _l_trim(r[:db] if db > 0 else [])


# ============================================================================================
# Stage 2a: RUNE-129, errors and erasures by Euclid + Forney (eqs. 14-19)


def _bch_decode(fam: CodeFamily, v: np.ndarray, erased: list[int],
                one_beyond: bool = False) -> tuple[np.ndarray | None, bool]:
    """Errors-and-erasures decoding of a generalized BCH code.

    ``v``: (43,) int, erased positions already set to 0. Corrects ``2 t + e <= 2T`` (28).
    With ``one_beyond`` and ``e`` odd, also tries ``2 t + e = 2T + 1`` (see
    :func:`_one_beyond`). Polynomials are in the log domain (see :func:`_l_mul`).

    Returns
    -------
    codeword : (43,) int or None
    beyond : bool
        True if the codeword came from the one-beyond step.
    """
    tb = _tables(fam)
    F, s, nu = tb.F, tb.s, tb.nu
    Z, half = F.zech, nu // 2
    e = len(erased)
    if e > s:
        return None, False
    S = tb.syndromes(v)                                  # S_(c0+i), i = 0..s-1   [eq. 10, 13]
    if not any(S):
        return (v.copy() if fam.is_codeword(v) else None), False
    Sl = F.log_table[S].tolist()
    # erasure locator E(x) = prod (1 - X_j x)                                       [eq. 17]
    E = [0]
    for j in erased:
        lx = tb.xlog_list[j] + half                      # log(-X_j)
        E.append(-1)
        for i in range(len(E) - 1, 0, -1):
            y = E[i - 1]
            if y >= 0:
                t = y + lx
                z = E[i]
                if z < 0:
                    E[i] = t % nu
                else:
                    zz = Z[(t - z) % nu]
                    E[i] = -1 if zz < 0 else (z + zz) % nu
    # T(x) = S(x) E(x) mod x^s, then Euclid on (x^s, T) until deg r < (s + e) / 2    [eq. 18]
    T = _l_trim(_l_mul(_l_trim(Sl), E, nu, Z, s))
    r0, r1 = [-1] * s + [0], T
    u0, u1 = [], [0]
    while r1 and 2 * (len(r1) - 1) >= s + e:                                   # [eq. 15]
        qt, rem = _l_divmod(r0, r1, nu, Z)
        r0, r1 = r1, rem
        u0, u1 = u1, _l_sub(u0, _l_mul(qt, u1, nu, Z), nu, Z)
    if u1 and u1[0] >= 0:
        out = _chien_forney(fam, v, erased, E, u1, r1, max_err=(s - e) // 2)
        if out is not None:
            return out, False
    if one_beyond and e % 2 == 1:
        return _one_beyond(fam, v, erased, E, r0, r1, u0, u1), True
    return None, False


def _chien_forney(fam: CodeFamily, v: np.ndarray, erased: list[int], E: list[int],
                  Lam: list[int], Om: list[int], max_err: int) -> np.ndarray | None:
    """Locate errors (roots of Lambda) and correct errors and erasures (eq. 19).

    ``Lam``, ``Om``: log-domain locator and evaluator, any scale (normalised here so that
    ``Lambda(0) = 1``). Returns the corrected word if it is a codeword, else None.
    """
    tb = _tables(fam)
    F, c0, nu = tb.F, tb.c0, tb.nu
    Z, half = F.zech, nu // 2
    if not Lam or Lam[0] < 0:
        return None
    l0 = Lam[0]                                          # normalise Lambda(0) = 1
    Lam = [(x - l0) % nu if x >= 0 else -1 for x in Lam]
    Om = [(x - l0) % nu if x >= 0 else -1 for x in Om]
    n_err = len(Lam) - 1
    if n_err > max_err:
        return None
    # Chien search: Lambda(X_j^-1) = 0 iff position j is in error                   [eq. 11]
    if n_err:
        vals = tb.eval_xinv(Lam)
        err_pos = np.nonzero(vals == 0)[0].tolist()
        if len(err_pos) != n_err or set(err_pos) & set(erased):
            return None
    else:
        err_pos = []
    positions = err_pos + list(erased)
    Gam = _l_mul(Lam, E, nu, Z)                          # Gamma = Lambda E
    p, log = F.p, F.log
    dGam = [(Gam[i] + log[i % p]) % nu if Gam[i] >= 0 and i % p else -1     # Gamma'
            for i in range(1, len(Gam))]
    om_v = F.log_table[tb.eval_xinv(Om)[positions]].tolist() if Om else [-1] * len(positions)
    dg_v = F.log_table[tb.eval_xinv(dGam)[positions]].tolist() if dGam else [-1] * len(positions)
    out = v.copy()
    for j, om, dg in zip(positions, om_v, dg_v):
        if dg < 0:
            return None
        if om < 0:
            val = 0
        else:   # e_j = -X_j^(1-c) Omega(X_j^-1) / Gamma'(X_j^-1)                    [eq. 19]
            val = F.exp[(om + half + (1 - c0) * tb.xlog_list[j] - dg) % nu]
        if val >= p or (val == 0 and j not in erased):
            return None                                  # not in GF(7): beyond capability
        out[j] = (out[j] - val) % p
    return out if fam.is_codeword(out) else None


def _l_axpby(F, a: list[int], la: int, b: list[int], lb: int) -> list[int]:
    """``gamma^la a + gamma^lb b`` (log domain; la/lb = -1 for a zero scalar)."""
    nu, Z = F.n_units, F.zech
    out = [(x + la) % nu if (x >= 0 and la >= 0) else -1 for x in a]
    out += [-1] * (len(b) - len(out))
    if lb >= 0:
        _l_accumulate(out, b, lb, nu, Z)
    return _l_trim(out)


def _parity_check_mod_q(G: np.ndarray, q: int) -> np.ndarray | None:
    """(M - k, M) parity-check matrix over Z_q of the code generated by the rows of G (k, M)."""
    A = G.copy() % q
    k, M = A.shape
    piv = []
    row = 0
    for col in range(M):
        if row == k:
            break
        nz = np.nonzero(A[row:, col])[0]
        if nz.size == 0:
            continue
        pr = row + int(nz[0])
        A[[row, pr]] = A[[pr, row]]
        A[row] = (A[row] * pow(int(A[row, col]), q - 2, q)) % q
        f = A[:, col].copy()
        f[row] = 0
        A = (A - f[:, None] * A[row][None, :]) % q
        piv.append(col)
        row += 1
    if row != k:
        return None
    free = [c for c in range(M) if c not in piv]
    H = np.zeros((len(free), M), dtype=np.int64)
    for i, fc in enumerate(free):          # x_fc = 1, x_piv = -A[r, fc]: G H^T = 0
        H[i, fc] = 1
        for r, pc in enumerate(piv):
            H[i, pc] = (-A[r, fc]) % q
    return H


def _one_error_punctured(fam: CodeFamily, obs: np.ndarray, known: np.ndarray
                         ) -> np.ndarray | None:
    """RUNE-129 with ``e = 27`` erasures and one error (``2t + e = 29``, t = 1).

    On the 16 known positions the code is a punctured [16, 7] code over Z_7 of distance
    ``>= d - e = 3``, so one error is located by its syndrome: ``H obs_K = y h_j`` for the
    error's position ``j`` and value ``y``. Returns a codeword or None.
    """
    q = fam.q
    K = np.nonzero(known)[0]
    H = _parity_check_mod_q(fam.generator_matrix[:, K], q)
    if H is None:
        return None
    o = obs[K].copy()
    syn = (H @ o) % q
    if np.any(syn):
        ys = np.arange(1, q)[:, None, None] * H[None, :, :] % q            # (q-1, M-k, M)
        hit = np.all(ys == syn[None, :, None], axis=1)                     # (q-1, M)
        yy, jj = np.nonzero(hit)
        if yy.size != 1:
            return None
        o[jj[0]] = (o[jj[0]] - (yy[0] + 1)) % q
    full = obs.copy()
    full[K] = o
    return _erasures_only(fam, full, known)


def _one_beyond(fam: CodeFamily, v: np.ndarray, erased: list[int], E: list[int],
                r0: list[int], r1: list[int], u0: list[int], u1: list[int]) -> np.ndarray | None:
    """RUNE-129 at ``2 nu + e = 2T + 1`` (e odd): one error more than the BCH bound allows.

    The true locator has degree ``nu = (2T + 1 - e) / 2`` and its evaluator degree
    ``<= D = (2T + e - 1) / 2``, so ``deg Lambda + deg Omega = 2T``: the key equation no longer
    has a unique solution. With Euclid's last two steps ``(u0, r0)`` (``deg r0 = D + 1``) and
    ``(u1, r1)`` (``deg r1 = D``, ``deg u1 = nu - 1``), every solution is
    ``alpha (u1, r1) + beta (x u1 + g u0, x r1 + g r0)`` with ``g = -lead(r1) / lead(r0)``
    (cancelling the degree-(D+1) term). Normalising ``Lambda(0) = 1`` leaves one parameter:
    ``Lambda = P + c H`` with ``P = u1 / u1(0)``, ``H(0) = 0``. At every true error position
    ``P(X_j^-1) + c H(X_j^-1) = 0``, so the true ``c`` is the value ``-P/H`` shared by ``nu``
    positions (for ``nu = 2`` other values are often shared by 2 chance positions too; up to 12
    candidates are tried, each verified). Only this generic degree pattern is handled (None
    otherwise) and ``nu >= 2``; the caller falls back to guessing an erased symbol.
    """
    tb = _tables(fam)
    F, s = tb.F, tb.s
    nu_f, half = tb.nu, tb.nu // 2
    e = len(erased)
    nu = (s + 1 - e) // 2
    D = (s + e - 1) // 2
    if nu < 2 or not u1 or u1[0] < 0 or len(r0) - 1 != D + 1 or len(r1) - 1 != D \
            or len(u1) - 1 != nu - 1:
        return None
    g = (r1[-1] - r0[-1] + half) % nu_f                  # log(-lead(r1) / lead(r0))
    xu1, xr1 = [-1] + u1, [-1] + r1
    H0 = _l_axpby(F, xu1, 0, u0, g)                      # x u1 + g u0
    W0 = _l_axpby(F, xr1, 0, r0, g)                      # x r1 + g r0
    inv_u10 = nu_f - u1[0]
    P, PW = [(x + inv_u10) % nu_f if x >= 0 else -1 for x in u1], \
        [(x + inv_u10) % nu_f if x >= 0 else -1 for x in r1]
    # H = H0 - H0(0) P  so that H(0) = 0 (and W the matching evaluator part)
    k = (H0[0] + half) % nu_f if H0 and H0[0] >= 0 else -1
    H = _l_axpby(F, H0, 0, P, k)
    W = _l_axpby(F, W0, 0, PW, k)
    if len(H) - 1 != nu:
        return None
    pv, hv = tb.eval_xinv(P), tb.eval_xinv(H)
    ok = np.nonzero(hv != 0)[0]
    if ok.size == 0:
        return None
    lp, lh = F.log_table[pv[ok]], F.log_table[hv[ok]]
    cl = np.where(lp >= 0, (lp - lh + half) % nu_f, -1)           # log(-p_j / h_j)
    vals, counts = np.unique(cl[cl >= 0], return_counts=True)
    # the true c is shared by nu positions; for nu = 2 chance pairs are common, so try every
    # value shared by >= 2 positions, most shared first (each try is verified)
    for idx in np.argsort(-counts, kind="stable")[:12]:
        if counts[idx] < 2:
            break
        c = int(vals[idx])
        Lam = _l_axpby(F, P, 0, H, c)
        Om = _l_axpby(F, PW, 0, W, c)
        out = _chien_forney(fam, v, erased, E, Lam, Om, max_err=nu)
        if out is not None:
            return out
    return None


# ============================================================================================
# Stage 3, RUNE-129: one past the BCH bound (2t + e = 29)


def _solve_mod_q(A: np.ndarray, b: np.ndarray, q: int) -> np.ndarray | None:
    """Unique solution x of ``x A = b`` over Z_q (q prime), A (k, M), b (M,); None if none."""
    k = A.shape[0]
    M = np.concatenate([A.T % q, (b % q)[:, None]], axis=1)          # (M, k + 1)
    row = 0
    for col in range(k):
        nz = np.nonzero(M[row:, col])[0]
        if nz.size == 0:
            return None
        piv = row + int(nz[0])
        M[[row, piv]] = M[[piv, row]]
        M[row] = (M[row] * pow(int(M[row, col]), q - 2, q)) % q
        f = M[:, col].copy()
        f[row] = 0
        M = (M - f[:, None] * M[row][None, :]) % q
        row += 1
    if np.any(M[row:, k]):
        return None                                                  # inconsistent
    return M[:k, k]


def _erasures_only(fam: CodeFamily, obs: np.ndarray, known: np.ndarray) -> np.ndarray | None:
    """The codeword agreeing with every known symbol, by linear algebra over Z_q (m G = obs)."""
    m = _solve_mod_q(fam.generator_matrix[:, known], obs[known], fam.q)
    if m is None:
        return None
    return (m @ fam.generator_matrix) % fam.q


# ============================================================================================
# Stage 2b: RUNE-43, Newton equations over GF(2^14) (eq. 12)


def _newton_system(fam: CodeFamily, S: dict[int, int], t: int) -> list[tuple[list[int], int]]:
    """Rows ``(coefficients of lambda_1..lambda_t, rhs)`` of the Newton equations that use
    only known syndromes (char 2: ``i lambda_i`` is ``lambda_i`` for odd i, 0 for even i)."""
    D = set(fam.known_syndromes)
    rows = []
    for i in range(1, t + 1):                            # S_i + sum_j<i l_j S_(i-j) + i l_i = 0
        if all(k in D for k in range(1, i + 1)):
            coef = [S[i - j] if j < i else (i % 2 if j == i else 0) for j in range(1, t + 1)]
            rows.append((coef, S[i]))
    for a, b in fam.known_runs:                          # S_i + sum_j l_j S_(i-j) = 0
        for i in range(a + t, b + 1):
            rows.append(([S[i - j] for j in range(1, t + 1)], S[i]))
    return rows


def _solve(F, rows: list[tuple[list[int], int]], nv: int) -> list[int] | None:
    """Unique solution of an over-determined linear system over GF(2^m), or None."""
    A = [r[0][:nv] + [r[1]] for r in rows]
    rank = 0
    for col in range(nv):
        piv = next((i for i in range(rank, len(A)) if A[i][col]), None)
        if piv is None:
            return None                                  # rank deficient: not unique
        A[rank], A[piv] = A[piv], A[rank]
        inv = F.inv(A[rank][col])
        A[rank] = [F.mul(inv, x) for x in A[rank]]
        for i in range(len(A)):
            if i != rank and A[i][col]:
                f = A[i][col]
                A[i] = [x ^ F.mul(f, y) for x, y in zip(A[i], A[rank])]
        rank += 1
    if any(A[i][nv] for i in range(rank, len(A))):
        return None                                      # inconsistent
    return [A[i][nv] for i in range(nv)]


def _newton_decode(fam: CodeFamily, v: np.ndarray, t_max: int) -> np.ndarray | None:
    tb = _tables(fam)
    F = tb.F
    Sl = tb.syndromes(v)                                 # S_0 .. S_42 (only D is meaningful)
    S = {j: Sl[j] for j in fam.known_syndromes}
    if not any(S.values()):
        return v.copy() if fam.is_codeword(v) else None
    rows = _newton_system(fam, S, t_max)
    for nv in range(1, t_max + 1):
        lam = _solve(F, rows, nv)
        if lam is None or lam[-1] == 0:
            continue
        vals = tb.eval_xinv([0] + [F.log[x] for x in lam])
        pos = np.nonzero(vals == 0)[0]
        if len(pos) != nv:
            continue
        out = v.copy()
        out[pos] ^= 1
        if fam.is_codeword(out):
            return out
    return None


# ============================================================================================
# Exhaustive search (stage 3 for RUNE-43; exact margins; test oracle)


@lru_cache(maxsize=None)
def _packed(fam: CodeFamily) -> tuple[np.ndarray, ...]:
    """Bit planes of every codeword as (q^k,) uint64: plane b holds bit b of each symbol."""
    cw = fam.all_codewords()
    nbits = int(fam.q - 1).bit_length()
    planes = []
    for b in range(nbits):
        bits = np.packbits((cw >> b) & 1, axis=1, bitorder="little")     # (M, 6)
        buf = np.zeros((len(cw), 8), dtype=np.uint8)
        buf[:, :bits.shape[1]] = bits
        planes.append(buf.view("<u8").ravel().copy())
    return tuple(planes)


_BIT = np.uint64(1) << np.arange(N, dtype=np.uint64)          # (43,) uint64, 2^j


def _pack_word(w: np.ndarray, b: int) -> np.uint64:
    """Bit ``b`` of each symbol of a (43,) word packed into a uint64 (bit j = position j)."""
    return np.bitwise_or.reduce(np.where((np.asarray(w) >> b) & 1 == 1, _BIT, np.uint64(0)))


def nearest_codewords(fam: CodeFamily, observed) -> tuple[int, int, int, int]:
    """Exhaustive search: the two codewords nearest to an observation on its known positions.

    Parameters
    ----------
    fam : CodeFamily
    observed : (43,) int, -1 = erasure

    Returns
    -------
    best : int
        Message index of the nearest codeword (ties: the smallest index).
    d1 : int
        Its distance (non-erased positions).
    second : int
        Message index of the next-nearest codeword.
    d2 : int
        Its distance.

    Notes
    -----
    Over all ``q^k`` codewords (every class, every rotation, constants), XOR and popcount of
    43-bit packed bit planes. RUNE-43: ~0.05 ms; RUNE-129: ~3-6 ms CPU, 20 MB cached on
    first use.
    """
    obs = fam._words(observed, allow_erasure=True)
    known = obs >= 0
    mask = _pack_word(known.astype(np.int64), 0)
    planes = _packed(fam)
    diff = None
    for b, P in enumerate(planes):
        ob = _pack_word(np.where(known, obs, 0), b)
        x = P ^ ob
        diff = x if diff is None else (diff | x)
    dist = np.bitwise_count(diff & mask)
    best = int(np.argmin(dist))
    d1 = int(dist[best])
    dist[best] = 255
    second = int(np.argmin(dist))
    return best, d1, second, int(dist[second])


# ============================================================================================
# The decoder


def _fail(fam: CodeFamily, obs: np.ndarray, reason: str, e: int) -> Decoding:
    c = obs.copy()
    c.setflags(write=False)
    return Decoding(ok=False, reason=reason, family=fam.name, erasures=e, corrected=c)


def _distance(obs: np.ndarray, known: np.ndarray, cw: np.ndarray) -> int:
    return int(np.count_nonzero(obs[known] != cw[known]))


def _rune129_guess(fam: CodeFamily, obs: np.ndarray, erased: np.ndarray) -> np.ndarray | None:
    """Stage 3, RUNE-129: try the 7 values of one erased symbol, decode with e - 1 erasures."""
    p0 = int(np.nonzero(erased)[0][0])
    rest = [int(j) for j in np.nonzero(erased)[0][1:]]
    known = ~erased
    e = int(erased.sum())
    for val in range(fam.q):
        v = np.where(erased, 0, obs)
        v[p0] = val
        cand, _ = _bch_decode(fam, v, rest)
        if cand is not None and 2 * _distance(obs, known, cand) + e <= fam.d - 1:
            return cand
    return None


def decode(fam: CodeFamily, observed, params: DecodeParams | None = None) -> Decoding:
    """Decode the symbols read around one ring.

    Parameters
    ----------
    fam : CodeFamily
        :data:`RUNE43` or :data:`RUNE129`.
    observed : (43,) int
        Symbols read counter-clockwise as printed from an arbitrary sector: RUNE-43 in {0, 1},
        RUNE-129 in Z_7; ``-1`` = erasure (occluded, outside the image, empty RUNE-129 sector).
    params : DecodeParams, optional

    Returns
    -------
    Decoding
        Truthy with id, rotation and evidence, or falsy with a reason (too many erasures, no
        codeword within capability, constant word, correction limit exceeded).

    Raises
    ------
    ValueError
        If ``observed`` is not 43 integers in ``-1..q-1``.
    """
    params = params or DecodeParams()
    # 1. validate
    obs = fam._words(observed, allow_erasure=True)
    if obs.ndim != 1:
        raise ValueError(f"decode takes one (43,) observation, got shape {obs.shape}; use "
                         "decode_many for a batch")
    erased = obs < 0
    known = ~erased
    e = int(erased.sum())
    dmax = fam.d - 1
    if e > dmax:
        return _fail(fam, obs, f"too many erasures: {e} > {dmax}", e)
    t_cap = (dmax - e) // 2
    if params.max_errors is not None:
        t_cap = min(t_cap, params.max_errors)

    def acceptable(c):
        return c is not None and _distance(obs, known, c) <= t_cap

    # 2. algebraic (paper)
    cand, method, near = None, "", None
    v0 = np.where(erased, 0, obs)
    beyond = False
    if fam.q == 7:
        if e <= _tables(fam).s:
            cand, beyond = _bch_decode(fam, v0, np.nonzero(erased)[0].tolist(),
                                       one_beyond=params.beyond_paper and e % 2 == 1
                                       and 2 * t_cap + e == dmax)
    elif e == 0 or not params.beyond_paper:
        # The paper's RUNE-43 decoder has no erasure path: fill erasures with 0, then with 1
        # (one of the two fillings is wrong in at most e/2 places).
        cand = _newton_decode(fam, v0, fam.paper_max_errors)
        if not acceptable(cand) and e:
            cand = _newton_decode(fam, np.where(erased, 1, obs), fam.paper_max_errors)
    if acceptable(cand):
        method = "search" if beyond else "algebraic"
    # 3. beyond the paper
    elif params.beyond_paper:
        cand = None
        if fam.q == 2:
            near = nearest_codewords(fam, obs)
            if near[1] <= t_cap:
                cand = fam.encode_message(near[0])
        elif e % 2 == 1 and 2 * t_cap + e == dmax:
            # (the one-beyond step already ran inside stage 2 for e <= 2T)
            if e == dmax:
                cand = _erasures_only(fam, obs, known)
            elif e == dmax - 2:
                cand = _one_error_punctured(fam, obs, known)
            if not acceptable(cand):
                cand = _rune129_guess(fam, obs, erased)
        if acceptable(cand):
            method = "search"
    if not method:
        limit = (f"max_errors={params.max_errors}" if t_cap < (dmax - e) // 2
                 else f"2t + e <= {dmax}")
        if not params.beyond_paper:
            limit += "; paper's decoder only, beyond_paper=False"
        return _fail(fam, obs, f"no codeword within capability: t <= {t_cap} errors with "
                               f"e = {e} erasures ({limit})", e)
    # 4. accept
    t = _distance(obs, known, cand)
    if cand[0] == cand[1] and np.all(cand == cand[0]):
        return _fail(fam, obs, "decodes to a constant word, which is not a tag", e)
    exact = params.exact_margin if params.exact_margin is not None else fam.q == 2
    if exact:
        best, d1, second, d2 = near if near is not None else nearest_codewords(fam, obs)
        if fam.message_index(cand) != best or d1 != t:   # pragma: no cover - impossible
            raise RuntimeError("internal error: exhaustive search disagrees with the decoder")
        margin = d2 - d1
    else:
        margin = fam.d - e - 2 * t
    # 5. align
    rho = align.canonical_rotation(cand)
    ident = fam.message_index(np.roll(cand, rho))
    cand = cand.astype(np.int64)
    cand.setflags(write=False)
    return Decoding(ok=True, reason="", family=fam.name, id=int(ident),
                    original_id=fam.original_id(ident), rotation=int(rho), errors=t,
                    erasures=e, corrected=cand, margin=int(margin), margin_exact=bool(exact),
                    method=method)
