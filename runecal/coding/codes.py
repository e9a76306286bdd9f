"""The two RUNE cyclic codes, their codebooks, ids and printed symbols (section 2.3.1 of [1]).

A :class:`CodeFamily` is data (length, alphabet, generator factors, splitting field and root of
unity) plus the generic machinery; the decoder in :mod:`runecal.coding.decode` is generic over
families. Nothing is pasted: the generator is the product of the paper's prime factors (eqs. 3
and 4), each checked irreducible and dividing ``x^43 - 1``; the field modulus is checked
irreducible and the root ``w`` of order 43; the known syndromes (the powers ``w^j`` that are roots
of g) and their consecutive runs are computed (see :meth:`CodeFamily.derivation_checks`).

Codewords (``c(x) = m(x) g(x) mod (x^43 - 1)``, message digits ``m_i`` least significant first)
are (43,) int arrays, coefficient of ``x^j`` at index ``j`` = printed sector ``j``. Since
``deg m < k = 43 - deg g`` the product never wraps, so ``m = c / g`` exactly and the *message
index* of a codeword is ``sum m_i q^i``.

Ids
---
* runecal id: the message index of the **canonically rotated** codeword (its shift with
  ``log_2 C_1 < 4`` over Z_173, :mod:`runecal.coding.align`; the first non-zero ``C_i`` when
  ``C_1 = 0``, which happens for 12 RUNE-43 and 108 RUNE-129 classes). Constant words are not
  tags.
  RUNE-129: 19152 ids in ``0 .. 7^7 - 1``; RUNE-43: 762 ids in ``0 .. 2^15 - 1``.
* original id (:meth:`CodeFamily.original_id`): RUNE-129: ``id mod 7^6``, the id printed by the
  original C++ implementation (artursg/RUNEtag), which drops the top base-7 digit; it is not
  unique (several classes share it). RUNE-43: the original library ships no RUNE-43 codebook,
  so there is nothing to interoperate with and the original id is the runecal id.

References
----------
.. [1] Bergamasco et al., "An Accurate and Robust Artificial Marker based on Cyclic Codes",
   IEEE TPAMI 38(12), 2016.
"""

from __future__ import annotations

from collections.abc import Sequence
from functools import cached_property

import numpy as np

from . import align
from .decode import Decoding, DecodeParams, decode
from .gf import GF, poly_divmod, poly_is_irreducible, poly_mul

__all__ = ["CodeFamily", "RUNE43", "RUNE129", "FAMILY_NAMES", "get_family"]

N = align.N


class CodeFamily:
    """One RUNE code: a cyclic code of length 43 over Z_q, with codebook, ids and decoder.

    Parameters
    ----------
    name : str
        ``"rune43"`` or ``"rune129"``.
    q : int
        Alphabet size (a prime): 2 or 7.
    layers : int
        Dot layers per sector on the print: 1 or 3.
    factors : sequence of sequence of int
        Prime factors of ``x^43 - 1`` whose product is the generator (lowest degree first).
    d : int
        The minimum Hamming distance claimed by the paper (13, 30); verified by the tests
        over the whole codebook. Capability: ``2 t + e <= d - 1``.
    field_modulus : sequence of int
        Modulus of the splitting field GF(q^m) used by the algebraic decoder.
    root : sequence of int
        Coefficients of the primitive 43rd root of unity ``w`` in that field.
    paper_known_runs : sequence of (int, int)
        The paper's inclusive ranges of consecutive powers ``w^j`` that are roots of g; checked.
    paper_max_errors : int
        Errors the paper's algebraic decoder handles without erasures (5, 14).

    Notes
    -----
    Everything heavy (field tables, codebook) is built on first use and cached.
    """

    n = N

    def __init__(self, name: str, q: int, layers: int, factors: Sequence[Sequence[int]], d: int,
                 field_modulus: Sequence[int], root: Sequence[int],
                 paper_known_runs: Sequence[tuple[int, int]], paper_max_errors: int):
        self.name = name
        self.q = int(q)
        self.layers = int(layers)
        self.factors = tuple(tuple(int(c) for c in f) for f in factors)
        self.d = int(d)
        self.field_modulus = tuple(field_modulus)
        self.root_coeffs = tuple(root)
        self.paper_known_runs = tuple(paper_known_runs)
        self.paper_max_errors = int(paper_max_errors)
        g = [1]
        for f in self.factors:
            g = poly_mul(g, f, self.q)
        #: (43 - k + 1,) int, generator coefficients lowest degree first (eqs. 3, 4).
        self.generator = np.array(g, dtype=np.int64)
        self.generator.setflags(write=False)
        #: Message length k = 43 - deg g.
        self.k = N - (len(g) - 1)
        #: Number of messages q^k (= number of codewords).
        self.n_messages = self.q ** self.k
        # (k, 43) generator matrix: row i = x^i g(x)
        G = np.zeros((self.k, N), dtype=np.int64)
        for i in range(self.k):
            G[i, i:i + len(g)] = g
        self.generator_matrix = G
        G.setflags(write=False)
        # The top k coefficients of c = m g are an invertible triangular map of m: c[r:] = m T
        r = N - self.k
        T = G[:, r:]                                  # (k, k), upper triangular, unit diagonal
        self._T_inv = self._inverse_mod_q(T)          # m = c[r:] @ T_inv (mod q)
        self._pow_q = self.q ** np.arange(self.k, dtype=np.int64)

    def __repr__(self) -> str:
        return f"CodeFamily({self.name!r}, q={self.q}, k={self.k}, d={self.d})"

    # ---- linear algebra helpers -----------------------------------------------------------

    def _inverse_mod_q(self, T: np.ndarray) -> np.ndarray:
        q, k = self.q, T.shape[0]
        A = np.concatenate([T % q, np.eye(k, dtype=np.int64)], axis=1)
        for col in range(k):
            piv = next(rw for rw in range(col, k) if A[rw, col] % q)
            A[[col, piv]] = A[[piv, col]]
            A[col] = (A[col] * pow(int(A[col, col]), q - 2, q)) % q
            for rw in range(k):
                if rw != col and A[rw, col]:
                    A[rw] = (A[rw] - A[rw, col] * A[col]) % q
        return A[:, k:]

    # ---- derived facts -----------------------------------------------------------------

    @cached_property
    def field(self) -> GF:
        """The splitting field GF(q^m) of ``x^43 - 1`` (built on first use)."""
        return GF(self.q, self.field_modulus)

    @cached_property
    def root(self) -> int:
        """The primitive 43rd root of unity ``w`` as a field element (int)."""
        return self.field.from_coeffs(self.root_coeffs)

    @cached_property
    def known_syndromes(self) -> tuple[int, ...]:
        """``D = {j in 0..42 : g(w^j) = 0}`` (eq. 7), computed."""
        F, w = self.field, self.root
        g = [int(c) for c in self.generator]
        return tuple(j for j in range(N) if F.poly_eval(g, F.pow(w, j)) == 0)

    @cached_property
    def known_runs(self) -> tuple[tuple[int, int], ...]:
        """Maximal runs ``(a, b)`` (inclusive, non-wrapping) of consecutive exponents in D."""
        D = set(self.known_syndromes)
        runs, j = [], 0
        while j < N:
            if j in D:
                a = j
                while j + 1 < N and j + 1 in D:
                    j += 1
                runs.append((a, j))
            j += 1
        return tuple(runs)

    def derivation_checks(self) -> list[str]:
        """Re-derive the paper's facts for this family; returns the violated ones (empty = ok).

        Checks: every factor is irreducible over Z_q and divides ``x^43 - 1``; the factors are
        distinct and exclude ``x - 1``; ``(x^43 - 1) / ((x - 1) g)`` is one more irreducible
        factor (the excluded one, eq. 3/4 text); the field modulus is irreducible; ``w`` has
        order 43; the paper's runs of consecutive powers of ``w`` are roots of g (section
        2.3.3: w^8..w^35 for RUNE-129; w^1..6, w^19..24, w^37..42 for RUNE-43); the number of
        non-constant classes is ``(q^k - q) / 43``; the alignment parameters hold for q.
        """
        bad = []
        q = self.q
        xn1 = [q - 1] + [0] * (N - 1) + [1]
        for f in self.factors:
            if not poly_is_irreducible(f, q):
                bad.append(f"factor {f} is not irreducible over Z_{q}")
            if poly_divmod(xn1, f, q)[1]:
                bad.append(f"factor {f} does not divide x^43 - 1")
        if len(set(self.factors)) != len(self.factors):
            bad.append("repeated factor")
        rest, rem = poly_divmod(xn1, poly_mul([q - 1, 1], list(self.generator), q), q)
        if rem or not poly_is_irreducible(rest, q) or len(rest) - 1 != len(self.factors[0]) - 1:
            bad.append(f"(x^43-1)/((x-1)g) = {rest} is not the one excluded prime factor")
        if not poly_is_irreducible(self.field_modulus, q):
            bad.append("field modulus is not irreducible")
        if self.field.order_of(self.root) != N:
            bad.append(f"w has order {self.field.order_of(self.root)}, not 43")
        D = set(self.known_syndromes)
        for a, b in self.paper_known_runs:
            if not set(range(a, b + 1)) <= D:
                bad.append(f"w^{a}..w^{b} are not all roots of g")
        if (self.n_messages - q) % N:
            bad.append("q^k - q is not a multiple of 43")
        bad += align.check_alignment_parameters(q)
        return bad

    # ---- words, messages, ids ----------------------------------------------------------

    def _words(self, word, allow_erasure: bool = False) -> np.ndarray:
        w = np.asarray(word)
        if w.shape[-1:] != (N,) or w.ndim > 2:
            raise ValueError(f"{self.name}: expected a (43,) or (B, 43) int array, got shape "
                             f"{w.shape}")
        if w.size and not np.issubdtype(w.dtype, np.integer):
            if not np.all(np.asarray(w, float) == np.round(np.asarray(w, float))):
                raise ValueError(f"{self.name}: symbols must be integers, got {w.dtype}")
        w = w.astype(np.int64)
        lo = -1 if allow_erasure else 0
        if w.size and (w.min() < lo or w.max() >= self.q):
            raise ValueError(f"{self.name}: symbols must be in {lo}..{self.q - 1}, got values "
                             f"{sorted(set(w[(w < lo) | (w >= self.q)].tolist()))[:5]}")
        return w

    def encode_message(self, index: int) -> np.ndarray:
        """Codeword ``c = m g mod (x^43 - 1)`` of a message index (no canonicalisation).

        Parameters
        ----------
        index : int
            ``sum m_i q^i`` in ``0 .. q^k - 1``.

        Returns
        -------
        (43,) int64
            Coefficients of ``c(x)``, lowest degree (sector 0) first.
        """
        index = int(index)
        if not 0 <= index < self.n_messages:
            raise ValueError(f"{self.name}: message index must be in 0..{self.n_messages - 1}, "
                             f"got {index}")
        m = (index // self._pow_q) % self.q
        return (m @ self.generator_matrix) % self.q

    def message_index(self, word) -> np.ndarray | int | None:
        """Message index ``sum m_i q^i`` of a codeword (``m = c / g``), or None/-1 if not one.

        Parameters
        ----------
        word : (43,) or (B, 43) int in 0..q-1

        Returns
        -------
        int or None for one word; (B,) int64 with -1 for non-codewords for a batch.
        """
        w = self._words(word)
        m = (w[..., N - self.k:] @ self._T_inv) % self.q
        ok = np.all((m @ self.generator_matrix) % self.q == w, axis=-1)
        idx = np.where(ok, m @ self._pow_q, -1)
        if w.ndim == 1:
            return int(idx) if ok else None
        return idx

    def is_codeword(self, word) -> bool | np.ndarray:
        """True where ``word`` (values 0..q-1) is divisible by g."""
        w = self._words(word)
        m = (w[..., N - self.k:] @ self._T_inv) % self.q
        ok = np.all((m @ self.generator_matrix) % self.q == w, axis=-1)
        return bool(ok) if w.ndim == 1 else ok

    def canonical(self, word) -> tuple[np.ndarray, int]:
        """Canonical rotation of a word (section 2.3.4).

        Parameters
        ----------
        word : (43,) int in 0..q-1
            Any non-constant word (codeword or not).

        Returns
        -------
        canonical_word : (43,) int64
            ``np.roll(word, rotation)``, the shift with ``log_2 C_1 < 4`` (or, when
            ``C_1 = 0``, the first non-zero ``C_i``: see
            :func:`runecal.coding.align.canonical_key`).
        rotation : int
            ``word[j] == canonical_word[(j + rotation) % 43]``.

        Raises
        ------
        ValueError
            If the word is constant (no canonical shift).
        """
        w = self._words(word)
        if w.ndim != 1:
            raise ValueError(f"canonical takes one (43,) word, got shape {w.shape}")
        rho = align.canonical_rotation(w)
        if rho < 0:
            raise ValueError(f"{self.name}: a constant word has no canonical rotation")
        return np.roll(w, rho), int(rho)

    def id_of(self, word) -> int | None:
        """runecal id of a word if it is (any rotation of) a non-constant codeword, else None."""
        w = self._words(word)
        if w.ndim != 1:
            raise ValueError(f"id_of takes one (43,) word, got shape {w.shape}")
        if np.all(w == w[0]):
            return None
        rho = align.canonical_rotation(w)
        if rho < 0:
            return None
        return self.message_index(np.roll(w, rho))

    def codeword(self, id: int) -> np.ndarray:
        """Canonical codeword of a runecal id, as printed (sector 0 first).

        Raises
        ------
        ValueError
            If ``id`` is not a valid id (out of range, constant, or not canonical).
        """
        c = self.encode_message(id)
        if np.all(c == c[0]) or not align.is_canonical(c):
            raise ValueError(f"{self.name}: {id} is not a valid id (its codeword is "
                             f"{'constant' if np.all(c == c[0]) else 'not canonical'})")
        return c

    def original_id(self, id: int) -> int:
        """Id printed by the original C++ implementation for a runecal id.

        RUNE-129: ``id mod 7^6`` (the original drops the top base-7 message digit; not unique).
        RUNE-43: the original library has no RUNE-43 codebook; defined as ``id`` itself.
        """
        id = int(id)
        if not 0 <= id < self.n_messages:
            raise ValueError(f"{self.name}: id must be in 0..{self.n_messages - 1}, got {id}")
        if self.q == 7:
            return id % 7 ** 6
        return id

    @cached_property
    def ids(self) -> np.ndarray:
        """(n_classes,) int64, sorted: every runecal id (canonical, non-constant codewords)."""
        cw = self.all_codewords()
        canon = np.concatenate([align.is_canonical(cw[i:i + 65536])
                                for i in range(0, len(cw), 65536)])
        ids = np.nonzero(canon)[0].astype(np.int64)
        ids.setflags(write=False)
        return ids

    @property
    def n_classes(self) -> int:
        """Number of tags: ``(q^k - q) / 43`` (762, 19152)."""
        return (self.n_messages - self.q) // N

    def all_codewords(self) -> np.ndarray:
        """(q^k, 43) uint8: every codeword, row ``i`` = :meth:`encode_message` (i).

        RUNE-129: 35 MB; built in ~0.2 s; not cached.
        """
        G = self.generator_matrix.astype(np.uint8)
        cw = np.zeros((1, N), dtype=np.uint8)
        for j in range(self.k):
            cw = np.concatenate([(cw + np.uint8(d) * G[j]) % np.uint8(self.q)
                                 for d in range(self.q)])
        return cw

    # ---- printed symbols ---------------------------------------------------------------

    def symbol_layers(self, s: int) -> tuple[bool, ...]:
        """Which layers (0 = innermost .. layers-1) carry a dot for symbol ``s``.

        RUNE-129: symbol ``s`` in Z_7 is printed as ``c = s + 1`` (1..7): layer 0 iff ``c & 4``,
        layer 1 iff ``c & 2``, layer 2 iff ``c & 1`` (the empty pattern c = 0 is never printed).
        RUNE-43: one layer, a dot iff ``s == 1``.
        """
        s = int(s)
        if not 0 <= s < self.q:
            raise ValueError(f"{self.name}: symbol must be in 0..{self.q - 1}, got {s}")
        if self.q == 2:
            return (s == 1,)
        c = s + 1
        return (bool(c & 4), bool(c & 2), bool(c & 1))

    def symbol_from_layers(self, present: Sequence[bool]) -> int:
        """Inverse of :meth:`symbol_layers`; ``-1`` (erasure) for an empty RUNE-129 sector."""
        present = tuple(bool(x) for x in present)
        if len(present) != self.layers:
            raise ValueError(f"{self.name}: expected {self.layers} layer flags, got "
                             f"{len(present)}")
        if self.q == 2:
            return int(present[0])
        c = 4 * present[0] + 2 * present[1] + present[2]
        return c - 1 if c else -1

    # ---- decoding ----------------------------------------------------------------------

    def decode(self, observed, params: DecodeParams | None = None) -> Decoding:
        """Decode symbols read around a ring; see :func:`runecal.coding.decode.decode`."""
        return decode(self, observed, params)

    def decode_many(self, observed, params: DecodeParams | None = None) -> list[Decoding]:
        """Decode a (B, 43) batch; a list of B :class:`~runecal.coding.decode.Decoding`."""
        obs = np.asarray(observed)
        if obs.ndim != 2 or obs.shape[1] != N:
            raise ValueError(f"decode_many expects a (B, 43) array, got shape {obs.shape}")
        return [decode(self, o, params) for o in obs]


#: RUNE-43: binary, one layer; g = eq. (3); decoding field GF(2^14).
RUNE43 = CodeFamily(
    "rune43", q=2, layers=1,
    factors=[
        [1, 0, 1, 0, 1, 0, 0, 1, 0, 0, 1, 0, 1, 0, 1],   # 1 + x^2 + x^4 + x^7 + x^10 + x^12 + x^14
        [1, 1, 0, 1, 0, 0, 0, 1, 0, 0, 0, 1, 0, 1, 1],   # 1 + x + x^3 + x^7 + x^11 + x^13 + x^14
    ],
    d=13,
    # x^14 + x^12 + x^11 + x^10 + x^9 + x^8 + x^4 + x^3 + 1
    field_modulus=[1, 0, 0, 1, 1, 0, 0, 0, 1, 1, 1, 1, 1, 0, 1],
    root=[1, 1, 1, 0, 1, 1, 0, 1],                         # x^7 + x^5 + x^4 + x^2 + x + 1
    paper_known_runs=[(1, 6), (19, 24), (37, 42)],
    paper_max_errors=5,
)

#: RUNE-129: Z_7, three layers; g = eq. (4); decoding field GF(7^6).
RUNE129 = CodeFamily(
    "rune129", q=7, layers=3,
    factors=[
        [1, 4, 1, 6, 1, 4, 1],    # 1 + 4x + x^2 + 6x^3 + x^4 + 4x^5 + x^6
        [1, 0, 4, 6, 4, 0, 1],    # 1 + 4x^2 + 6x^3 + 4x^4 + x^6
        [1, 1, 3, 5, 3, 1, 1],    # 1 + x + 3x^2 + 5x^3 + 3x^4 + x^5 + x^6
        [1, 5, 5, 0, 5, 5, 1],    # 1 + 5x + 5x^2 + 5x^4 + 5x^5 + x^6
        [1, 6, 0, 2, 0, 6, 1],    # 1 + 6x + 2x^3 + 6x^5 + x^6
        [1, 6, 4, 3, 4, 6, 1],    # 1 + 6x + 4x^2 + 3x^3 + 4x^4 + 6x^5 + x^6
    ],
    d=30,
    field_modulus=[1, 6, 0, 2, 0, 6, 1],                 # x^6 + 6x^5 + 2x^3 + 6x + 1
    root=[0, 6, 5, 0, 4, 1],                              # x^5 + 4x^4 + 5x^2 + 6x
    paper_known_runs=[(8, 35)],
    paper_max_errors=14,
)

FAMILY_NAMES = ("rune43", "rune129")


def get_family(name: str) -> CodeFamily:
    """The :class:`CodeFamily` called ``name`` (``"rune43"`` or ``"rune129"``)."""
    fams = {"rune43": RUNE43, "rune129": RUNE129}
    if name not in fams:
        raise ValueError(f"unknown RUNE family {name!r}; expected one of {list(fams)}")
    return fams[name]
