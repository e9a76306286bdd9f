"""Finite fields for the RUNE codes: polynomials over GF(p) and extension fields GF(p^m).

Section 2.3.3 of [1] decodes RUNE-129 in GF(7^6) and RUNE-43 in GF(2^14), the splitting fields
of ``x^43 - 1`` over GF(7) and GF(2) (43 divides 7^6 - 1 and 2^14 - 1). Everything here is
derived at run time from the modulus: the field is built from it, checked irreducible, and its
log/antilog tables are generated from a primitive element that is searched for, not pasted.

Representation
--------------
* A polynomial over GF(p) is a list (or 1-D int array) of coefficients in ``0..p-1``, **lowest
  degree first**; ``[]`` (or all zeros) is the zero polynomial.
* An element of GF(p^m) = GF(p)[x] / (f(x)) is a Python ``int`` in ``0..p^m - 1``: the residue
  polynomial ``a_0 + a_1 x + ... + a_{m-1} x^{m-1}`` is the integer ``sum a_i p^i``. So the
  prime subfield GF(p) is the integers ``0..p-1`` themselves, and ``x`` is the integer ``p``.

References
----------
.. [1] F. Bergamasco, A. Albarelli, L. Cosmo, E. Rodola, A. Torsello, "An Accurate and Robust
   Artificial Marker based on Cyclic Codes", IEEE TPAMI 38(12), 2016.
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np

__all__ = [
    "is_prime",
    "prime_factors",
    "poly_trim",
    "poly_add",
    "poly_sub",
    "poly_mul",
    "poly_divmod",
    "poly_gcd",
    "poly_powmod",
    "poly_is_irreducible",
    "GF",
]


# --------------------------------------------------------------------------------------------
# Integers


def is_prime(n: int) -> bool:
    """Trial-division primality test (the numbers here are < 10^6)."""
    n = int(n)
    if n < 2:
        return False
    i = 2
    while i * i <= n:
        if n % i == 0:
            return False
        i += 1
    return True


def prime_factors(n: int) -> list[int]:
    """Distinct prime factors of ``n >= 1``, increasing."""
    n = int(n)
    if n < 1:
        raise ValueError(f"prime_factors needs n >= 1, got {n}")
    out = []
    d = 2
    while d * d <= n:
        if n % d == 0:
            out.append(d)
            while n % d == 0:
                n //= d
        d += 1
    if n > 1:
        out.append(n)
    return out


# --------------------------------------------------------------------------------------------
# Polynomials over GF(p): lists of ints, lowest degree first


def poly_trim(a: Sequence[int], p: int) -> list[int]:
    """Reduce coefficients mod ``p`` and drop leading (highest-degree) zeros."""
    out = [int(c) % p for c in a]
    while out and out[-1] == 0:
        out.pop()
    return out


def poly_add(a: Sequence[int], b: Sequence[int], p: int) -> list[int]:
    """``a + b`` over GF(p)."""
    n = max(len(a), len(b))
    return poly_trim([(a[i] if i < len(a) else 0) + (b[i] if i < len(b) else 0)
                      for i in range(n)], p)


def poly_sub(a: Sequence[int], b: Sequence[int], p: int) -> list[int]:
    """``a - b`` over GF(p)."""
    return poly_add(a, [-c for c in b], p)


def poly_mul(a: Sequence[int], b: Sequence[int], p: int) -> list[int]:
    """``a * b`` over GF(p)."""
    a, b = poly_trim(a, p), poly_trim(b, p)
    if not a or not b:
        return []
    out = [0] * (len(a) + len(b) - 1)
    for i, ai in enumerate(a):
        if ai:
            for j, bj in enumerate(b):
                out[i + j] += ai * bj
    return poly_trim(out, p)


def poly_divmod(a: Sequence[int], b: Sequence[int], p: int) -> tuple[list[int], list[int]]:
    """Quotient and remainder of ``a / b`` over GF(p) (``b`` non-zero).

    Raises
    ------
    ZeroDivisionError
        If ``b`` is the zero polynomial.
    """
    a, b = poly_trim(a, p), poly_trim(b, p)
    if not b:
        raise ZeroDivisionError("polynomial division by zero")
    inv_lead = pow(b[-1], p - 2, p)
    r = list(a)
    q = [0] * max(len(a) - len(b) + 1, 0)
    for shift in range(len(a) - len(b), -1, -1):
        c = r[shift + len(b) - 1] * inv_lead % p
        q[shift] = c
        if c:
            for j, bj in enumerate(b):
                r[shift + j] = (r[shift + j] - c * bj) % p
    return poly_trim(q, p), poly_trim(r, p)


def poly_gcd(a: Sequence[int], b: Sequence[int], p: int) -> list[int]:
    """Monic greatest common divisor over GF(p) (``[]`` if both are zero)."""
    a, b = poly_trim(a, p), poly_trim(b, p)
    while b:
        a, b = b, poly_divmod(a, b, p)[1]
    if not a:
        return []
    inv = pow(a[-1], p - 2, p)
    return [c * inv % p for c in a]


def poly_powmod(a: Sequence[int], e: int, f: Sequence[int], p: int) -> list[int]:
    """``a^e mod f`` over GF(p), by square and multiply."""
    result = [1]
    base = poly_divmod(a, f, p)[1]
    while e > 0:
        if e & 1:
            result = poly_divmod(poly_mul(result, base, p), f, p)[1]
        base = poly_divmod(poly_mul(base, base, p), f, p)[1]
        e >>= 1
    return poly_divmod(result, f, p)[1]


def poly_is_irreducible(f: Sequence[int], p: int) -> bool:
    """Rabin's irreducibility test over GF(p).

    ``f`` of degree ``d`` is irreducible iff ``x^(p^d) = x (mod f)`` and
    ``gcd(x^(p^(d/r)) - x, f) = 1`` for every prime ``r`` dividing ``d``.
    """
    f = poly_trim(f, p)
    d = len(f) - 1
    if d < 1:
        return False
    if d == 1:
        return True

    def x_pow_p_pow(i: int) -> list[int]:  # x^(p^i) mod f, by i successive p-th powers
        h = [0, 1]
        for _ in range(i):
            h = poly_powmod(h, p, f, p)
        return h

    if poly_sub(x_pow_p_pow(d), [0, 1], p) != []:
        return False
    for r in prime_factors(d):
        g = poly_gcd(poly_sub(x_pow_p_pow(d // r), [0, 1], p), f, p)
        if len(g) != 1:
            return False
    return True


# --------------------------------------------------------------------------------------------
# Extension fields


class GF:
    """The finite field GF(p^m) = GF(p)[x] / (f(x)) with log/antilog tables.

    Parameters
    ----------
    p : int
        The characteristic, a prime.
    modulus : sequence of int, length m + 1
        ``f(x)`` lowest degree first, monic (last coefficient 1), irreducible over GF(p).

    Raises
    ------
    ValueError
        If ``p`` is not prime, or ``f`` is not monic of degree >= 1, or not irreducible.

    Notes
    -----
    Elements are ints (see the module docstring). ``exp[k]`` is ``gamma^k`` for the primitive
    element ``gamma`` found by :meth:`_find_primitive` (the smallest int of full order
    ``p^m - 1``); ``exp`` has length ``2 (p^m - 1)`` so that ``exp[log[a] + log[b]]`` needs no
    reduction. ``log[0]`` is a sentinel (``-1``). ``zech[d] = log(1 + gamma^d)`` (Zech
    logarithm, ``-1`` when ``1 + gamma^d = 0``) lets the decoders add in the log domain.
    For odd ``p``, scalar :meth:`add` uses a table of
    digit-wise sums of "half elements" (the low and high ``ceil(m/2)`` base-p digits), so a
    scalar add is two lookups; for ``p = 2`` it is XOR. Building GF(7^6) takes ~0.1 s.
    """

    def __init__(self, p: int, modulus: Sequence[int]):
        p = int(p)
        if not is_prime(p):
            raise ValueError(f"GF needs a prime characteristic, got p={p}")
        f = [int(c) for c in modulus]
        if len(f) < 2 or f[-1] != 1 or any(not 0 <= c < p for c in f):
            raise ValueError(f"modulus must be monic with coefficients in 0..{p - 1}, lowest "
                             f"degree first; got {list(modulus)}")
        if not poly_is_irreducible(f, p):
            raise ValueError(f"modulus {f} is not irreducible over GF({p})")
        self.p = p
        self.m = m = len(f) - 1
        self.modulus = tuple(f)
        self.order = q = p ** m
        self.n_units = q - 1
        self._pw = p ** np.arange(m, dtype=np.int64)

        self.primitive = self._find_primitive()
        powers = self._power_table(self.primitive)  # (q - 1, m) digits of gamma^k
        exp = (powers.astype(np.int64) @ self._pw).astype(np.int64)
        log = np.full(q, -1, dtype=np.int64)
        log[exp] = np.arange(q - 1)
        if np.any(log[1:] < 0):  # pragma: no cover - would mean gamma is not primitive
            raise ValueError("internal error: power table does not cover the field")
        self.exp_table = np.concatenate([exp, exp])       # (2 (q - 1),)
        self.log_table = log                               # (q,), log[0] = -1
        self.digits = np.zeros((q, m), dtype=np.int64)     # (q, m) base-p digits of each int
        rem = np.arange(q, dtype=np.int64)
        for i in range(m):
            self.digits[:, i] = rem % p
            rem //= p
        # Python lists for fast scalar lookups in the decoders' inner loops.
        self.exp = self.exp_table.tolist()
        self.log = self.log_table.tolist()
        # Zech logarithms: 1 + gamma^d = gamma^zech[d] (-1 where 1 + gamma^d = 0), so that in
        # the log domain gamma^a + gamma^b = gamma^(a + zech[b - a]): one lookup per addition.
        one_plus = self.digits[exp].copy()
        one_plus[:, 0] = (one_plus[:, 0] + 1) % p
        self.zech_table = log[one_plus @ self._pw]                       # (q - 1,)
        import array
        self.zech = array.array("q", self.zech_table.tolist())
        if p == 2:
            self._half = None
            self.neg_list = list(range(q))
        else:
            h = (m + 1) // 2
            self._half = hb = p ** h
            dh = np.stack([(np.arange(hb) // p ** i) % p for i in range(h)], axis=1)
            s = (dh[:, None, :] + dh[None, :, :]) % p                    # (hb, hb, h)
            self.add_half = (s @ (p ** np.arange(h))).reshape(-1).tolist()  # hb*hb entries
            self.neg_list = ((((-self.digits) % p) @ self._pw)).tolist()

    # ---- construction helpers ----------------------------------------------------------

    def _mulmat(self, a: int) -> np.ndarray:
        """(m, m) int matrix ``M`` over GF(p) with ``digits(a*b) = M @ digits(b) mod p``."""
        p, m, f = self.p, self.m, self.modulus
        v = [(a // p ** i) % p for i in range(m)]
        cols = []
        for _ in range(m):
            cols.append(v)
            top = v[-1]
            v = [0] + v[:-1]                       # multiply by x ...
            if top:                                 # ... and reduce with x^m = -(f_0 + ...)
                v = [(v[i] - top * f[i]) % p for i in range(m)]
        return np.array(cols, dtype=np.int64).T

    def _matpow(self, M: np.ndarray, e: int) -> np.ndarray:
        R = np.eye(self.m, dtype=np.int64)
        while e > 0:
            if e & 1:
                R = (R @ M) % self.p
            M = (M @ M) % self.p
            e >>= 1
        return R

    def _find_primitive(self) -> int:
        """Smallest int ``gamma`` whose multiplicative order is ``p^m - 1``."""
        n = self.order - 1
        factors = prime_factors(n)
        one = np.zeros(self.m, dtype=np.int64)
        one[0] = 1
        for gamma in range(2, self.order):
            M = self._mulmat(gamma)
            if all(not np.array_equal(self._matpow(M, n // r)[:, 0], one) for r in factors):
                return gamma
        raise ValueError("no primitive element found")  # pragma: no cover - impossible

    def _power_table(self, gamma: int) -> np.ndarray:
        """(p^m - 1, m) digits of ``gamma^k``, k = 0.., built in blocks of matrix products."""
        n = self.order - 1
        M = self._mulmat(gamma)
        block = min(1024, n)
        first = np.zeros((self.m, block), dtype=np.int64)
        v = np.zeros(self.m, dtype=np.int64)
        v[0] = 1
        for k in range(block):
            first[:, k] = v
            v = (M @ v) % self.p
        MB = self._matpow(M, block)
        blocks = [first]
        while block * len(blocks) < n:
            blocks.append((MB @ blocks[-1]) % self.p)
        return np.concatenate(blocks, axis=1)[:, :n].T

    # ---- conversions -------------------------------------------------------------------

    def from_coeffs(self, coeffs: Sequence[int]) -> int:
        """Element from its residue polynomial's coefficients (lowest degree first)."""
        coeffs = poly_divmod(coeffs, self.modulus, self.p)[1]
        return int(sum(c * self.p ** i for i, c in enumerate(coeffs)))

    def coeffs(self, a: int) -> list[int]:
        """The ``m`` coefficients of element ``a`` (lowest degree first)."""
        self._check(a)
        return [int(c) for c in self.digits[a]]

    def _check(self, a: int) -> None:
        if not 0 <= a < self.order:
            raise ValueError(f"{a!r} is not an element of GF({self.p}^{self.m})")

    # ---- scalar arithmetic -------------------------------------------------------------

    def add(self, a: int, b: int) -> int:
        """``a + b``."""
        if self._half is None:
            return a ^ b
        hb = self._half
        t = self.add_half
        return t[(a % hb) * hb + b % hb] + hb * t[(a // hb) * hb + b // hb]

    def neg(self, a: int) -> int:
        """``-a``."""
        return self.neg_list[a]

    def sub(self, a: int, b: int) -> int:
        """``a - b``."""
        return self.add(a, self.neg_list[b])

    def mul(self, a: int, b: int) -> int:
        """``a * b``."""
        if a == 0 or b == 0:
            return 0
        return self.exp[self.log[a] + self.log[b]]

    def inv(self, a: int) -> int:
        """``1 / a``.

        Raises
        ------
        ZeroDivisionError
            If ``a == 0``.
        """
        if a == 0:
            raise ZeroDivisionError("inverse of 0 in a finite field")
        return self.exp[(self.n_units - self.log[a]) % self.n_units]

    def div(self, a: int, b: int) -> int:
        """``a / b`` (``ZeroDivisionError`` if ``b == 0``)."""
        if b == 0:
            raise ZeroDivisionError("division by 0 in a finite field")
        if a == 0:
            return 0
        return self.exp[self.log[a] - self.log[b] + self.n_units]

    def pow(self, a: int, e: int) -> int:
        """``a^e`` for any integer ``e`` (``a != 0`` if ``e < 0``)."""
        if a == 0:
            if e < 0:
                raise ZeroDivisionError("0 to a negative power")
            return 1 if e == 0 else 0
        return self.exp[(self.log[a] * e) % self.n_units]

    def order_of(self, a: int) -> int:
        """Multiplicative order of the non-zero element ``a``."""
        if a == 0:
            raise ValueError("0 has no multiplicative order")
        from math import gcd
        return self.n_units // gcd(self.log[a], self.n_units)

    # ---- polynomials over GF(p^m) (lists of ints, lowest degree first) -------------------

    def poly_eval(self, coeffs: Sequence[int], x: int) -> int:
        """Horner evaluation of a polynomial with coefficients in this field at ``x``."""
        acc = 0
        for c in reversed(coeffs):
            acc = self.add(self.mul(acc, x), c)
        return acc

    def poly_eval_logs(self, coeffs: Sequence[int], xlog: np.ndarray) -> np.ndarray:
        """Evaluate one polynomial at many non-zero points given by their logs (vectorised).

        Parameters
        ----------
        coeffs : sequence of int, length L
            Coefficients (field elements), lowest degree first.
        xlog : (P,) int array
            ``log_gamma`` of the evaluation points.

        Returns
        -------
        (P,) int64 array
            The values, as field elements.
        """
        xlog = np.asarray(xlog, dtype=np.int64)
        nz = [(i, self.log[c]) for i, c in enumerate(coeffs) if c]
        if not nz:
            return np.zeros(xlog.shape, dtype=np.int64)
        idx = np.array([i for i, _ in nz], dtype=np.int64)
        lc = np.array([lg for _, lg in nz], dtype=np.int64)
        terms = self.exp_table[(lc[None, :] + idx[None, :] * xlog[:, None]) % self.n_units]
        return (self.digits[terms].sum(axis=1) % self.p) @ self._pw

    def poly_eval_lc(self, coef_logs: Sequence[int], xlog: np.ndarray) -> np.ndarray:
        """Like :meth:`poly_eval_logs`, with coefficients given by their logs (-1 = zero)."""
        xlog = np.asarray(xlog, dtype=np.int64)
        nz = [(i, lg) for i, lg in enumerate(coef_logs) if lg >= 0]
        if not nz:
            return np.zeros(xlog.shape, dtype=np.int64)
        idx = np.array([i for i, _ in nz], dtype=np.int64)
        lc = np.array([lg for _, lg in nz], dtype=np.int64)
        terms = self.exp_table[(lc[None, :] + idx[None, :] * xlog[:, None]) % self.n_units]
        return (self.digits[terms].sum(axis=1) % self.p) @ self._pw

    def __repr__(self) -> str:
        return f"GF({self.p}^{self.m}, modulus={list(self.modulus)})"
