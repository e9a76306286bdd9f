"""Codes, codebooks, ids, alignment and the original implementation's code list (sec. 2.3)."""

import numpy as np
import pytest

from runecal.coding import FAMILY_NAMES, RUNE43, RUNE129, get_family
from runecal.coding import align
from runecal.coding.gf import poly_divmod, poly_mul
from runecal.testing import data_dir

FAMS = [RUNE43, RUNE129]
ORIGINAL = data_dir() / "original-rune129-codes" / "codes.txt"

# Paper, eq. (6): the codeword of message 9135 (digits 0,3,4,5,3 least significant first).
PAPER_9135 = [0, 3, 0, 6, 2, 4, 6, 2, 5, 6, 1, 6, 6, 1, 5, 4, 4, 3, 4, 6, 2, 6,
              1, 5, 0, 6, 1, 1, 0, 1, 4, 5, 4, 1, 3, 1, 2, 0, 6, 1, 3, 0, 0]


@pytest.fixture(scope="module")
def books():
    return {f.name: f.all_codewords() for f in FAMS}


def _roll_rows(words: np.ndarray, rho: np.ndarray) -> np.ndarray:
    """Row-wise np.roll(words[b], rho[b])."""
    cols = (np.arange(43)[None, :] - rho[:, None]) % 43
    return np.take_along_axis(words, cols, axis=1)


# ---- derivation -----------------------------------------------------------------------------

@pytest.mark.parametrize("fam", FAMS, ids=lambda f: f.name)
def test_derivation_checks_pass(fam):
    assert fam.derivation_checks() == []


def test_parameters():
    assert (RUNE43.name, RUNE43.n, RUNE43.q, RUNE43.layers, RUNE43.k, RUNE43.d) == \
        ("rune43", 43, 2, 1, 15, 13)
    assert (RUNE129.name, RUNE129.n, RUNE129.q, RUNE129.layers, RUNE129.k, RUNE129.d) == \
        ("rune129", 43, 7, 3, 7, 30)
    assert RUNE43.generator.shape == (29,) and RUNE129.generator.shape == (37,)
    for fam in FAMS:
        assert fam.generator[-1] == 1                            # monic
        # g divides x^43 - 1, and the cofactor is (x - 1) times one excluded prime factor
        xn1 = [fam.q - 1] + [0] * 42 + [1]
        quo, rem = poly_divmod(xn1, fam.generator.tolist(), fam.q)
        assert rem == [] and len(quo) - 1 == 43 - len(fam.generator) + 1
    assert get_family("rune43") is RUNE43 and get_family("rune129") is RUNE129
    assert FAMILY_NAMES == ("rune43", "rune129")
    with pytest.raises(ValueError, match="unknown RUNE family"):
        get_family("rune44")


def test_known_syndromes_and_bch_runs():
    # RUNE-129: w^8..w^35 (28 consecutive) are roots of g and no longer run exists   [sec 2.3.3]
    runs = RUNE129.known_runs
    assert max(b - a + 1 for a, b in runs) == 28
    assert (8, 35) in runs
    assert len(RUNE129.known_syndromes) == 43 - 7          # deg g = 36 roots among w^j
    # RUNE-43: the three runs of 6 consecutive powers, and no longer run
    long_runs = [r for r in RUNE43.known_runs if r[1] - r[0] + 1 >= 6]
    assert long_runs == [(1, 6), (19, 24), (37, 42)]
    assert len(RUNE43.known_syndromes) == 28
    # D is a union of cyclotomic cosets {j q^i mod 43}, as for any code over Z_q
    for fam in FAMS:
        D = set(fam.known_syndromes)
        assert {(j * fam.q) % 43 for j in D} == D
        assert 0 not in D                                  # g(1) != 0: constants are codewords


# ---- codebooks ------------------------------------------------------------------------------

@pytest.mark.parametrize("fam", FAMS, ids=lambda f: f.name)
def test_codebook_is_the_cyclic_code(fam, books):
    cw = books[fam.name]
    assert cw.shape == (fam.q ** fam.k, 43)
    # rows are c = m g in message-index order
    rng = np.random.default_rng(11)
    for i in rng.integers(0, len(cw), size=50).tolist():
        assert np.array_equal(cw[i], fam.encode_message(i))
    # distinct, closed under cyclic shift, and every row is divisible by g
    sample = cw[rng.integers(0, len(cw), size=2000)]
    assert fam.is_codeword(np.roll(sample, 1, axis=1)).all()
    assert np.array_equal(fam.message_index(sample), fam.message_index(sample).clip(0))
    idx = fam.message_index(cw[::97])
    assert np.array_equal(idx, np.arange(0, len(cw), 97))


@pytest.mark.parametrize("fam", FAMS, ids=lambda f: f.name)
def test_minimum_distance(fam, books):
    # linear code: minimum distance = minimum weight over the non-zero codewords
    cw = books[fam.name]
    weights = np.count_nonzero(cw[1:], axis=1)
    assert weights.min() == fam.d
    assert (weights == fam.d).sum() > 0


@pytest.mark.parametrize("fam,n_classes", [(RUNE43, 762), (RUNE129, 19152)],
                         ids=["rune43", "rune129"])
def test_class_count_and_ids(fam, n_classes, books):
    assert fam.n_classes == n_classes == (fam.q ** fam.k - fam.q) // 43
    ids = fam.ids
    assert ids.shape == (n_classes,)
    assert np.all(np.diff(ids) > 0)
    cw = books[fam.name]
    # every class of 43 shifts has exactly one canonical member: expanding the ids by all 43
    # shifts yields every non-constant codeword exactly once
    canon = cw[ids].astype(np.int64)
    shifted = np.concatenate([np.roll(canon, -r, axis=1) for r in range(43)])
    allidx = np.sort(fam.message_index(shifted))
    const = np.nonzero((cw == cw[:, :1]).all(axis=1))[0]
    assert len(const) == fam.q
    expected = np.setdiff1d(np.arange(len(cw)), const)
    assert np.array_equal(allidx, expected)
    # constant words are not tags
    assert not np.isin(const, ids).any()


def test_c1_zero_classes_counted():
    """The paper says C_1 != 0 for every non-constant codeword; that is false here."""
    for fam, n_zero in ((RUNE43, 12), (RUNE129, 108)):
        canon = fam.all_codewords()[fam.ids]
        i, ph = align.canonical_key(canon)
        assert (i != 1).sum() == n_zero
        assert np.all(ph[i != 1] < align.ALIGN_K) and np.all(i >= 1)
        # for those classes C_1 really is 0 in every rotation
        c1 = (canon[i != 1].astype(np.int64) @ align._OMEGA_POW) % align.ALIGN_R
        assert np.all(c1 == 0)


# ---- paper example and id numbering ---------------------------------------------------------

def test_paper_example_9135():
    c = RUNE129.encode_message(9135)
    assert c.tolist() == PAPER_9135
    # p(x) = 3x^4 + 5x^3 + 4x^2 + 3x: the product c = p g never wraps around x^43 - 1
    assert poly_mul([0, 3, 4, 5, 3], RUNE129.generator.tolist(), 7) == \
        [x for x in PAPER_9135[:41]]
    canon, rho = RUNE129.canonical(c)
    assert rho == 7                                        # "a shift of 7 to the right"
    assert np.array_equal(canon, np.roll(c, 7))
    assert canon[:10].tolist() == [2, 0, 6, 1, 3, 0, 0, 0, 3, 0]
    assert RUNE129.id_of(c) == 152133
    assert RUNE129.message_index(canon) == 152133
    assert RUNE129.original_id(152133) == 34484
    assert np.array_equal(RUNE129.codeword(152133), canon)
    d = RUNE129.decode(c)
    assert (d.id, d.original_id, d.rotation) == (152133, 34484, 7)


@pytest.fixture(scope="module")
def original():
    if not ORIGINAL.is_file():
        pytest.skip(f"the original implementation's code list is not present ({ORIGINAL})")
    lines = ORIGINAL.read_text().split("\n")
    count = int(lines[0])
    rows = np.array([[int(x) for x in ln.split()] for ln in lines[1:] if ln.strip()])
    return count, rows


def test_original_implementation_code_list(original):
    """All 17000 lines of the original C++ codegen output interoperate."""
    count, rows = original
    assert count == 17000 and rows.shape == (17000, 45)
    assert np.all(rows[:, 1] == 43)
    orig_ids, words = rows[:, 0], rows[:, 2:]
    assert np.all(RUNE129.is_codeword(words))
    assert np.all(align.canonical_rotation(words) == 0)      # listed in canonical rotation
    full = RUNE129.message_index(words)
    assert np.all(full >= 0)
    assert np.all(np.isin(full, RUNE129.ids))
    assert np.array_equal(full % 7 ** 6, orig_ids)
    assert [RUNE129.original_id(int(i)) for i in full[:200]] == orig_ids[:200].tolist()
    assert full[orig_ids == 8].tolist() == [705902]          # the README's example
    assert len(set(full.tolist())) == 17000
    # decoding every listed word from a random rotation gives back the original id
    rng = np.random.default_rng(5)
    sel = rng.choice(17000, size=300, replace=False)
    for k in sel.tolist():
        r = int(rng.integers(43))
        d = RUNE129.decode(np.roll(words[k], -r))
        assert d and d.id == full[k] and d.original_id == orig_ids[k] and d.rotation == r


def test_original_ids_are_not_unique():
    orig = RUNE129.ids % 7 ** 6
    assert len(np.unique(orig)) < len(orig)   # why runecal ids are the full index


def test_rune43_original_id_is_identity():
    for i in RUNE43.ids[:20].tolist():
        assert RUNE43.original_id(i) == i
    with pytest.raises(ValueError):
        RUNE43.original_id(2 ** 15)


# ---- alignment ------------------------------------------------------------------------------

def test_alignment_parameters():
    assert align.ALIGN_R == 173 and align.OMEGA == 16
    for q in (2, 7):
        assert align.check_alignment_parameters(q) == []
    assert align.check_alignment_parameters(17) != []      # 16 > q fails


@pytest.mark.parametrize("fam", FAMS, ids=lambda f: f.name)
def test_every_shift_of_sampled_codewords_aligns(fam, books):
    rng = np.random.default_rng(21)
    ids = rng.choice(fam.ids, size=min(400, len(fam.ids)), replace=False)
    # include every class whose alignment uses C_i, i > 1
    i, _ = align.canonical_key(books[fam.name][fam.ids])
    ids = np.union1d(ids, fam.ids[i != 1])
    canon = books[fam.name][ids].astype(np.int64)
    for r in range(43):
        obs = np.roll(canon, -r, axis=1)                   # obs[j] = canon[(j + r) % 43]
        rho = align.canonical_rotation(obs)
        assert np.all(rho == r)
        assert np.array_equal(_roll_rows(obs, rho), canon)
    for k in range(0, len(ids), max(1, len(ids) // 40)):
        r = int(rng.integers(43))
        w = np.roll(canon[k], -r)
        cw, rho = fam.canonical(w)
        assert rho == r and np.array_equal(cw, canon[k]) and fam.id_of(w) == ids[k]
        assert np.array_equal(fam.codeword(int(ids[k])), canon[k])


def test_alignment_by_eq_21_22_matches_rolling(books):
    """Aligning in the Fourier domain (eq. 21) and inverting (eq. 22) gives the canonical word."""
    rng = np.random.default_rng(4)
    for fam in FAMS:
        words = books[fam.name][rng.integers(0, len(books[fam.name]), size=300)]
        words = words[align.phase1(words) >= 0].astype(np.int64)
        C = align.fourier(words)
        assert np.array_equal(align.inverse_fourier(C), words)     # eq. 22 inverts eq. 20
        ell = align.phase1(words) // align.ALIGN_K                  # l = floor(phi_1 / k)
        i = np.arange(43)
        factor = np.array([[pow(align.ALIGN_ALPHA, (-align.ALIGN_K * int(l) * int(ii)) % 172,
                                173) for ii in i] for l in ell])
        C_hat = (C * factor) % 173                                  # eq. 21
        aligned = align.inverse_fourier(C_hat)
        assert np.all(align.phase1(aligned) < align.ALIGN_K)
        assert np.array_equal(aligned, _roll_rows(words, align.canonical_rotation(words)))


def test_canonical_of_non_codewords_and_errors():
    rng = np.random.default_rng(9)
    w = rng.integers(0, 7, size=43)
    cw, rho = RUNE129.canonical(w)                          # alignment works for any word
    assert np.array_equal(np.roll(w, rho), cw) and align.is_canonical(cw)
    assert RUNE129.id_of(w) is None                         # but it is not a codeword
    with pytest.raises(ValueError, match="constant"):
        RUNE129.canonical(np.full(43, 3))
    assert RUNE129.id_of(np.full(43, 3)) is None            # constant codeword: not a tag
    assert RUNE43.id_of(np.ones(43, int)) is None
    with pytest.raises(ValueError, match="symbols"):
        RUNE43.id_of(np.full(43, 2))
    with pytest.raises(ValueError, match="shape"):
        RUNE129.canonical(np.zeros(42, int))


def test_codeword_rejects_invalid_ids():
    with pytest.raises(ValueError, match="not a valid id"):
        RUNE129.codeword(9135)                              # not canonical (rotation 7)
    with pytest.raises(ValueError, match="not a valid id"):
        RUNE129.codeword(0)                                 # the zero word
    with pytest.raises(ValueError, match="message index"):
        RUNE129.codeword(7 ** 7)
    with pytest.raises(ValueError, match="message index"):
        RUNE43.encode_message(-1)
    ids = set(RUNE43.ids.tolist())
    for i in range(2 ** 15):
        if i not in ids:
            with pytest.raises(ValueError):
                RUNE43.codeword(i)
            break


# ---- printed symbols ------------------------------------------------------------------------

def test_symbols_and_layers():
    assert RUNE43.symbol_layers(0) == (False,) and RUNE43.symbol_layers(1) == (True,)
    assert RUNE43.symbol_from_layers([True]) == 1 and RUNE43.symbol_from_layers([False]) == 0
    for s in range(7):
        layers = RUNE129.symbol_layers(s)
        c = s + 1                                           # printed pattern 1..7
        assert layers == (bool(c & 4), bool(c & 2), bool(c & 1))
        assert any(layers)                                  # the empty pattern is never printed
        assert RUNE129.symbol_from_layers(layers) == s
    assert RUNE129.symbol_from_layers([False, False, False]) == -1
    assert RUNE129.symbol_layers(6) == (True, True, True)
    assert RUNE129.symbol_layers(0) == (False, False, True)
    with pytest.raises(ValueError):
        RUNE129.symbol_layers(7)
    with pytest.raises(ValueError):
        RUNE129.symbol_from_layers([True, False])
    with pytest.raises(ValueError):
        RUNE43.symbol_layers(-1)
