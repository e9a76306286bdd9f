"""Code alignment by the integer Fourier transform over Z_173 (section 2.3.4 of [1]).

A RUNE tag is read from an arbitrary starting sector, so the decoder sees a cyclic shift of a
codeword. Every class of cyclic shifts has one *canonical* member, the shift whose first Fourier
coefficient has the smallest phase: with ``r = k n + 1 = 4 * 43 + 1 = 173`` prime and ``alpha =
2`` primitive in Z_173, ``omega = alpha^k = 16`` has order ``n = 43`` and

    C_i = sum_j omega^(i j) c_j  (mod 173)                                      [eq. 20]

Shifting a word left by ``s`` (``c'_j = c_(j+s)``) multiplies ``C_1`` by ``omega^-s``, i.e.
subtracts ``4 s`` from its phase ``phi_1 = log_2 C_1`` (mod 172 = 4 * 43). Exactly one shift
brings the phase into ``[0, 4)``: ``s = floor(phi_1 / 4)`` (the paper's ``l``), eq. 21.
Contrary to the paper, some non-constant codewords have ``C_1 = 0``; for them the first
non-zero ``C_i`` plays its role (:func:`canonical_key`). Constant words have no canonical shift.

Rotation convention (the one every runecal module uses): ``canonical_rotation(word)`` returns
``rho`` with ``word[j] == canonical[(j + rho) % 43]``, i.e. position ``j`` of the observed word
is printed sector ``(j + rho) % 43``; so ``canonical = np.roll(word, rho)`` and ``rho = -l mod
43``.

References
----------
.. [1] Bergamasco et al., "An Accurate and Robust Artificial Marker based on Cyclic Codes",
   IEEE TPAMI 38(12), 2016, section 2.3.4.
"""

from __future__ import annotations

import numpy as np

from .gf import is_prime

__all__ = [
    "N",
    "ALIGN_K",
    "ALIGN_R",
    "ALIGN_ALPHA",
    "OMEGA",
    "check_alignment_parameters",
    "fourier",
    "inverse_fourier",
    "phase1",
    "canonical_key",
    "canonical_rotation",
    "is_canonical",
]

#: Code length (sectors).
N = 43
#: The paper's k: r = k n + 1 is prime.
ALIGN_K = 4
#: The prime modulus r = 4 * 43 + 1.
ALIGN_R = ALIGN_K * N + 1
#: A primitive element of Z_r^x.
ALIGN_ALPHA = 2
#: alpha^k, a primitive n-th root of unity in Z_r.
OMEGA = pow(ALIGN_ALPHA, ALIGN_K, ALIGN_R)

_OMEGA_POW = np.array([pow(OMEGA, j, ALIGN_R) for j in range(N)], dtype=np.int64)  # (43,)
# (43, 43): _DFT[i, j] = omega^(i j) mod r  (eq. 20)
_DFT = np.array([[pow(OMEGA, i * j, ALIGN_R) for j in range(N)] for i in range(N)], dtype=np.int64)
_IDFT = np.array([[pow(OMEGA, (-i * j) % N, ALIGN_R) for j in range(N)] for i in range(N)],
                 dtype=np.int64)
_N_INV = pow(N, ALIGN_R - 2, ALIGN_R)
_LOG = np.full(ALIGN_R, -1, dtype=np.int64)                # discrete log base alpha, log[0] = -1
_LOG[[pow(ALIGN_ALPHA, e, ALIGN_R) for e in range(ALIGN_R - 1)]] = np.arange(ALIGN_R - 1)


def check_alignment_parameters(q: int) -> list[str]:
    """The conditions of section 2.3.4, checked for an alphabet of size ``q``.

    Returns
    -------
    list of str
        Violated conditions (empty if all hold): ``r`` prime, ``alpha`` primitive in Z_r,
        ``alpha^k`` of order ``n``, ``alpha^k > q`` (so symbols 0..q-1 are distinct residues
        and the transform of a non-constant word can be inverted exactly).
    """
    bad = []
    if not is_prime(ALIGN_R):
        bad.append(f"r = {ALIGN_R} is not prime")
    if len({pow(ALIGN_ALPHA, e, ALIGN_R) for e in range(ALIGN_R - 1)}) != ALIGN_R - 1:
        bad.append(f"alpha = {ALIGN_ALPHA} is not primitive mod {ALIGN_R}")
    order = next(e for e in range(1, ALIGN_R) if pow(OMEGA, e, ALIGN_R) == 1)
    if order != N:
        bad.append(f"alpha^k = {OMEGA} has order {order}, not {N}")
    if not OMEGA > q:
        bad.append(f"alpha^k = {OMEGA} is not > q = {q}")
    return bad


def _as_words(words) -> np.ndarray:
    w = np.asarray(words)
    if w.shape[-1:] != (N,) or w.ndim > 2:
        raise ValueError(f"expected a (43,) or (B, 43) word array, got shape {w.shape}")
    if not np.issubdtype(w.dtype, np.integer):
        raise ValueError(f"words must be integers, got dtype {w.dtype}")
    return w.astype(np.int64)


def fourier(words) -> np.ndarray:
    """All Fourier coefficients over Z_173 (eq. 20).

    Parameters
    ----------
    words : (43,) or (B, 43) int
        Symbols, sector 0 first.

    Returns
    -------
    (43,) or (B, 43) int64
        ``C_0 .. C_42`` in ``0..172``.
    """
    w = _as_words(words)
    return (w @ _DFT.T) % ALIGN_R


def inverse_fourier(coeffs) -> np.ndarray:
    """Inverse transform ``c_i = n^-1 sum_j omega^(-i j) C_j mod r`` (eq. 22)."""
    C = _as_words(coeffs)
    return (((C @ _IDFT.T) % ALIGN_R) * _N_INV) % ALIGN_R


def phase1(words) -> np.ndarray | int:
    """Phase ``phi_1 = log_2 C_1`` in ``0..171`` of each word, ``-1`` where ``C_1 = 0``."""
    w = _as_words(words)
    ph = _LOG[(w @ _OMEGA_POW) % ALIGN_R]
    return int(ph) if ph.ndim == 0 else ph


#: (43,) inverses mod 43 (index 0 unused)
_INV_N = np.array([0] + [pow(j, N - 2, N) for j in range(1, N)], dtype=np.int64)


def canonical_key(words) -> tuple[np.ndarray | int, np.ndarray | int]:
    """Index ``i`` of the Fourier coefficient that fixes the canonical shift, and its phase.

    The paper (section 2.3.4) uses ``C_1`` and states that it is non-zero for every
    non-constant codeword. That is **not** so for these codes: 12 RUNE-43 classes and 108
    RUNE-129 classes have ``C_1 = 0`` (counted over the whole codebooks in the tests). runecal
    keeps the paper's rule whenever ``C_1 != 0`` and otherwise uses the first non-zero ``C_i``,
    ``i >= 1``: a left shift by ``s`` multiplies ``C_i`` by ``omega^(-i s)``, i.e. subtracts
    ``4 (i s mod 43)`` from its phase, and ``i`` is invertible mod 43, so again exactly one
    shift puts the phase in ``[0, 4)``. Only constant words (all ``C_i = 0`` for ``i >= 1``,
    because ``alpha^k > q`` lets eq. 22 invert the transform) have no canonical shift.

    Returns
    -------
    i : int or (B,) int64
        1..42, or 0 for a constant word.
    phase : int or (B,) int64
        ``log_2 C_i`` in 0..171, or -1 for a constant word.
    """
    w = _as_words(words)
    w2 = w.reshape(-1, N)
    ph = _LOG[(w2 @ _OMEGA_POW) % ALIGN_R]
    i = np.where(ph >= 0, 1, 0)
    zero = np.nonzero(ph < 0)[0]
    if zero.size:
        C = fourier(w2[zero])                               # (Z, 43)
        nz = C[:, 1:] != 0
        has = nz.any(axis=1)
        first = np.argmax(nz, axis=1) + 1
        i[zero] = np.where(has, first, 0)
        ph[zero] = np.where(has, _LOG[C[np.arange(zero.size), first]], -1)
    if w.ndim == 1:
        return int(i[0]), int(ph[0])
    return i, ph


def canonical_rotation(words) -> np.ndarray | int:
    """Rotation ``rho`` of each word relative to its canonical shift (``-1`` if constant).

    Parameters
    ----------
    words : (43,) or (B, 43) int

    Returns
    -------
    int or (B,) int64
        ``rho`` with ``word[j] == canonical[(j + rho) % 43]``; the canonical word is
        ``np.roll(word, rho)`` and has ``log_2 C_1 < 4`` (eq. 21), or, if ``C_1 = 0``,
        ``log_2 C_i < 4`` for the first non-zero ``C_i`` (see :func:`canonical_key`).
    """
    i, ph = canonical_key(words)
    i, ph = np.asarray(i), np.asarray(ph)
    s = ((ph // ALIGN_K) * _INV_N[i]) % N                      # left shift to canonical
    rho = np.where(ph < 0, -1, (-s) % N)
    return int(rho) if rho.ndim == 0 else rho


def is_canonical(words) -> np.ndarray | bool:
    """True where a word is its own canonical shift (and not constant)."""
    _, ph = canonical_key(words)
    ok = (np.asarray(ph) >= 0) & (np.asarray(ph) < ALIGN_K)
    return bool(ok) if ok.ndim == 0 else ok
