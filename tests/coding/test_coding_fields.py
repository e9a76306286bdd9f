"""Finite-field layer: polynomials over GF(p), GF(7^6) and GF(2^14) of section 2.3.3."""

import numpy as np
import pytest

from runecal.coding import RUNE43, RUNE129
from runecal.coding.gf import (GF, is_prime, poly_divmod, poly_gcd, poly_is_irreducible,
                               poly_mul, poly_powmod, prime_factors)


def test_integers():
    assert [n for n in range(30) if is_prime(n)] == [2, 3, 5, 7, 11, 13, 17, 19, 23, 29]
    assert prime_factors(7 ** 6 - 1) == [2, 3, 19, 43]
    assert prime_factors(2 ** 14 - 1) == [3, 43, 127]
    with pytest.raises(ValueError):
        prime_factors(0)


def test_poly_arithmetic_roundtrip():
    rng = np.random.default_rng(1)
    for p in (2, 3, 7):
        for _ in range(50):
            a = rng.integers(0, p, size=rng.integers(1, 12)).tolist()
            b = rng.integers(0, p, size=rng.integers(1, 8)).tolist()
            if not any(b):
                continue
            q, r = poly_divmod(a, b, p)
            back = poly_mul(q, b, p)
            back = [(x + (r[i] if i < len(r) else 0)) % p for i, x in
                    enumerate(back + [0] * max(0, len(r) - len(back)))]
            while back and back[-1] == 0:
                back.pop()
            a_t = [x % p for x in a]
            while a_t and a_t[-1] == 0:
                a_t.pop()
            assert back == a_t
            assert len(r) < len([x for x in b]) or not r


def test_irreducibility_small_cases():
    assert poly_is_irreducible([1, 0, 1], 3)          # x^2 + 1 over GF(3)
    assert not poly_is_irreducible([1, 0, 1], 2)      # (x + 1)^2 over GF(2)
    assert poly_is_irreducible([1, 1, 1], 2)          # x^2 + x + 1
    assert not poly_is_irreducible([1, 1, 0, 1, 1], 2)  # (x^2+x+1)^2
    # A product of two irreducible quadratics over GF(7) is not irreducible although it
    # has no root (the degree-4 gcd test catches it).
    # x^2 + 1 (-1 is not a square mod 7) and x^2 + x + 3 (discriminant 3, not a square)
    f = poly_mul([1, 0, 1], [3, 1, 1], 7)
    assert poly_is_irreducible([1, 0, 1], 7) and poly_is_irreducible([3, 1, 1], 7)
    assert not poly_is_irreducible([3, 0, 1], 7)      # x^2 + 3 = (x - 2)(x + 2) mod 7
    assert not poly_is_irreducible(f, 7)
    assert poly_gcd(f, [1, 0, 1], 7) == [1, 0, 1]


def test_gf_rejects_bad_modulus():
    with pytest.raises(ValueError, match="not irreducible"):
        GF(2, [1, 0, 1])
    with pytest.raises(ValueError, match="prime"):
        GF(4, [1, 1, 1])
    with pytest.raises(ValueError, match="monic"):
        GF(7, [1, 6, 0, 2, 0, 6, 3])


@pytest.mark.parametrize("fam", [RUNE43, RUNE129], ids=lambda f: f.name)
def test_field_axioms_and_tables(fam):
    F = fam.field
    assert F.order == fam.q ** F.m and F.order in (2 ** 14, 7 ** 6)
    # log/exp are inverse bijections on the units
    assert np.array_equal(F.log_table[F.exp_table[:F.n_units]], np.arange(F.n_units))
    assert F.order_of(F.primitive) == F.n_units
    rng = np.random.default_rng(7)
    for a, b, c in rng.integers(0, F.order, size=(3000, 3)).tolist():
        assert F.mul(a, F.add(b, c)) == F.add(F.mul(a, b), F.mul(a, c))
        assert F.add(F.sub(a, b), b) == a
        assert F.add(a, F.neg(a)) == 0
        if b:
            assert F.mul(F.div(a, b), b) == a
            assert F.mul(b, F.inv(b)) == 1
        if a and b:  # Zech logarithm: g^la + g^lb = g^(la + zech[lb - la])
            la, lb = F.log[a], F.log[b]
            z = F.zech[(lb - la) % F.n_units]
            s = F.add(a, b)
            assert (s == 0) if z < 0 else (F.exp[(la + z) % F.n_units] == s)
    # the prime subfield is 0..p-1 and adds like Z_p
    for a in range(fam.q):
        for b in range(fam.q):
            assert F.add(a, b) == (a + b) % fam.q
            assert F.mul(a, b) == (a * b) % fam.q
    # x^m reduces by the modulus: from_coeffs(x^m) == -(f_0 + ... + f_{m-1} x^{m-1})
    xm = [0] * F.m + [1]
    assert F.coeffs(F.from_coeffs(xm)) == [(-c) % fam.q for c in F.modulus[:-1]]


@pytest.mark.parametrize("fam", [RUNE43, RUNE129], ids=lambda f: f.name)
def test_root_is_primitive_43rd_root(fam):
    F, w = fam.field, fam.root
    assert F.pow(w, 43) == 1
    assert all(F.pow(w, j) != 1 for j in range(1, 43))
    assert F.order_of(w) == 43
    # the 43 powers of w are exactly the roots of x^43 - 1 in the field
    roots = {F.pow(w, j) for j in range(43)}
    assert len(roots) == 43
    assert all(F.pow(r, 43) == 1 for r in roots)


def test_field_moduli_as_specified():
    # GF(7^6): x^6 + 6x^5 + 2x^3 + 6x + 1, w = x^5 + 4x^4 + 5x^2 + 6x
    assert RUNE129.field_modulus == (1, 6, 0, 2, 0, 6, 1)
    assert RUNE129.field.coeffs(RUNE129.root) == [0, 6, 5, 0, 4, 1]
    # GF(2^14): x^14+x^12+x^11+x^10+x^9+x^8+x^4+x^3+1, alpha = x^7+x^5+x^4+x^2+x+1
    exps = [i for i, c in enumerate(RUNE43.field_modulus) if c]
    assert exps == [0, 3, 4, 8, 9, 10, 11, 12, 14]
    assert [i for i, c in enumerate(RUNE43.field.coeffs(RUNE43.root)) if c] == [0, 1, 2, 4, 5, 7]
    for fam in (RUNE43, RUNE129):
        assert poly_is_irreducible(fam.field_modulus, fam.q)
        # the field modulus divides x^(q^m) - x (Rabin), re-checked directly
        h = poly_powmod([0, 1], fam.q ** fam.field.m, fam.field_modulus, fam.q)
        assert h == [0, 1]


@pytest.mark.parametrize("fam", [RUNE43, RUNE129], ids=lambda f: f.name)
def test_vectorised_poly_eval_matches_horner(fam):
    F = fam.field
    rng = np.random.default_rng(3)
    for _ in range(20):
        coeffs = rng.integers(0, F.order, size=rng.integers(1, 15)).tolist()
        xs = rng.integers(1, F.order, size=10).tolist()
        xlog = np.array([F.log[x] for x in xs])
        got = F.poly_eval_logs(coeffs, xlog)
        got_lc = F.poly_eval_lc([F.log[c] for c in coeffs], xlog)
        want = [F.poly_eval(coeffs, x) for x in xs]
        assert got.tolist() == want and got_lc.tolist() == want
