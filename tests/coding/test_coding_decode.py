"""Decoding with errors and erasures: within capability always right, beyond it bounded.

Ground truth is synthetic: a random tag, a random reading rotation, random error positions and
values and random erasures (seeded). "Capability" is 2t + e <= d - 1 (RUNE-43: 12, RUNE-129:
29); the paper's decoders reach 5 errors (RUNE-43) and 2t + e <= 28 (RUNE-129).
"""

import numpy as np
import pytest

from runecal.coding import RUNE43, RUNE129, DecodeParams, Decoding, nearest_codewords

FAMS = [RUNE43, RUNE129]


def corrupt(fam, rng, t, e, burst=False):
    """A random tag read from a random sector with t symbol errors and e erasures.

    Returns (observed (43,), id, rotation, truth in observed order (43,), error positions).
    """
    ident = int(rng.choice(fam.ids))
    rot = int(rng.integers(43))
    truth = np.roll(fam.codeword(ident), -rot)            # truth[j] = canon[(j + rot) % 43]
    obs = truth.copy()
    if burst:                                              # an occluded arc of e sectors
        start = int(rng.integers(43))
        er = (start + np.arange(e)) % 43
        rest = np.setdiff1d(np.arange(43), er)
        ep = rng.choice(rest, size=t, replace=False)
    else:
        pos = rng.permutation(43)
        ep, er = pos[:t], pos[t:t + e]
    obs[ep] = (obs[ep] + rng.integers(1, fam.q, size=t)) % fam.q
    obs[er] = -1
    return obs, ident, rot, truth, ep


def brute_force(fam, obs):
    """Independent oracle: distances to every codeword on the known positions."""
    cw = fam.all_codewords()
    known = obs >= 0
    dist = np.count_nonzero(cw[:, known] != obs[known], axis=1)
    order = np.argsort(dist, kind="stable")
    return dist[order[0]], dist[order[1]], order[0]


def check_ok(fam, d, obs, ident, rot, truth, t, e):
    assert isinstance(d, Decoding) and d, d.reason
    assert d.ok and d.reason == "" and d.family == fam.name
    assert (d.id, d.rotation, d.errors, d.erasures) == (ident, rot, t, e)
    assert d.original_id == fam.original_id(ident)
    assert np.array_equal(d.corrected, truth)
    canon = fam.codeword(ident)
    j = np.nonzero(obs == truth)[0]                        # rotation convention
    assert np.all(obs[j] == canon[(j + d.rotation) % 43])
    assert d.margin >= 1
    if not d.margin_exact:
        assert d.margin == fam.d - e - 2 * t


# ---- clean words and every rotation ---------------------------------------------------------

@pytest.mark.parametrize("fam", FAMS, ids=lambda f: f.name)
def test_clean_every_rotation(fam):
    rng = np.random.default_rng(100)
    for ident in rng.choice(fam.ids, size=12, replace=False).tolist():
        canon = fam.codeword(ident)
        for r in range(43):
            obs = np.roll(canon, -r)
            d = fam.decode(obs)
            check_ok(fam, d, obs, ident, r, obs, 0, 0)
            assert d.method == "algebraic"


def test_rune43_exact_margin_on_clean_words_is_distance_to_nearest_other_codeword():
    rng = np.random.default_rng(101)
    for ident in rng.choice(RUNE43.ids, size=30, replace=False).tolist():
        obs = RUNE43.codeword(ident)
        d = RUNE43.decode(obs)
        d1, d2, _ = brute_force(RUNE43, obs)
        assert d.margin_exact and d1 == 0 and d.margin == d2 >= RUNE43.d


# ---- exhaustive small patterns --------------------------------------------------------------

def test_rune43_all_single_and_double_errors():
    canon = RUNE43.codeword(int(RUNE43.ids[123]))
    obs0 = np.roll(canon, -17)
    for a in range(43):
        for b in range(a, 43):
            obs = obs0.copy()
            obs[a] ^= 1
            if b != a:
                obs[b] ^= 1
            d = RUNE43.decode(obs)
            check_ok(RUNE43, d, obs, int(RUNE43.ids[123]), 17, obs0, 1 + (b != a), 0)


def test_rune129_all_single_errors_and_erasures():
    ident = int(RUNE129.ids[4567])
    obs0 = np.roll(RUNE129.codeword(ident), -30)
    for j in range(43):
        for delta in range(1, 7):
            obs = obs0.copy()
            obs[j] = (obs[j] + delta) % 7
            check_ok(RUNE129, RUNE129.decode(obs), obs, ident, 30, obs0, 1, 0)
        obs = obs0.copy()
        obs[j] = -1
        check_ok(RUNE129, RUNE129.decode(obs), obs, ident, 30, obs0, 0, 1)


# ---- random sweeps within capability --------------------------------------------------------

def _patterns(fam, n, rng):
    cap = fam.d - 1
    pairs = [(t, e) for e in range(cap + 1) for t in range((cap - e) // 2 + 1)]
    # every (t, e) pair at least 3 times, the rest uniformly at random
    out = [p for p in pairs for _ in range(3)]
    out += [pairs[i] for i in rng.integers(0, len(pairs), size=max(0, n - len(out)))]
    return out


@pytest.mark.parametrize("fam,n", [(RUNE43, 3000), (RUNE129, 3000)], ids=["rune43", "rune129"])
def test_random_sweep_within_capability(fam, n):
    rng = np.random.default_rng(2024 + fam.q)
    methods = set()
    for k, (t, e) in enumerate(_patterns(fam, n, rng)):
        obs, ident, rot, truth, _ = corrupt(fam, rng, t, e, burst=(k % 4 == 0))
        d = fam.decode(obs)
        check_ok(fam, d, obs, ident, rot, truth, t, e)
        methods.add(d.method)
        # the paper's decoder alone handles its own range
        paper_ok = (2 * t + e <= 28) if fam.q == 7 else (t <= 5 and e == 0)
        if paper_ok:
            assert d.method == "algebraic"
    assert methods == {"algebraic", "search"}


def test_rune129_code_limit_cases():
    """2t + e = 29: one past the BCH bound, incl. 29 erased sectors and 14 errors + 1 erasure."""
    rng = np.random.default_rng(77)
    for e in range(1, 30, 2):                              # every split of 2t + e = 29
        t = (29 - e) // 2
        for k in range(16):
            obs, ident, rot, truth, _ = corrupt(RUNE129, rng, t, e, burst=k % 2 == 0)
            d = RUNE129.decode(obs)
            check_ok(RUNE129, d, obs, ident, rot, truth, t, e)
            assert d.method == "search"
            # the paper's decoder refuses these (and never guesses)
            p = RUNE129.decode(obs, DecodeParams(beyond_paper=False))
            assert not p and p.id == -1 and "capability" in p.reason


def test_rune43_six_errors():
    rng = np.random.default_rng(78)
    for _ in range(200):
        obs, ident, rot, truth, _ = corrupt(RUNE43, rng, 6, 0)
        d = RUNE43.decode(obs)
        check_ok(RUNE43, d, obs, ident, rot, truth, 6, 0)
        assert d.method == "search"
        assert not RUNE43.decode(obs, DecodeParams(beyond_paper=False))


def test_paper_mode_rune43_with_erasures():
    rng = np.random.default_rng(79)
    n_ok = 0
    for _ in range(300):
        t, e = int(rng.integers(0, 3)), int(rng.integers(1, 5))
        obs, ident, rot, truth, _ = corrupt(RUNE43, rng, t, e)
        d = RUNE43.decode(obs, DecodeParams(beyond_paper=False))
        if d:                                   # filling erasures may or may not succeed ...
            check_ok(RUNE43, d, obs, ident, rot, truth, t, e)   # ... but is never wrong
            n_ok += 1
    # fill-with-0 / fill-with-1 puts at most t + e/2 <= 4 errors on one filling: always decodes
    assert n_ok == 300


# ---- margins, limits, batching --------------------------------------------------------------

def test_rune129_exact_margin_matches_brute_force():
    rng = np.random.default_rng(80)
    for t, e in [(0, 0), (3, 0), (5, 10), (10, 6), (14, 0), (0, 29)]:
        obs, ident, rot, truth, _ = corrupt(RUNE129, rng, t, e)
        d = RUNE129.decode(obs, DecodeParams(exact_margin=True))
        check_ok(RUNE129, d, obs, ident, rot, truth, t, e)
        d1, d2, best = brute_force(RUNE129, obs)
        assert d.margin_exact and d1 == t and d.margin == d2 - d1
        assert d.margin >= RUNE129.d - e - 2 * t            # the documented lower bound
        nb = nearest_codewords(RUNE129, obs)
        assert nb[0] == best and nb[1] == d1 and nb[3] == d2


def test_max_errors_limits_corrections():
    rng = np.random.default_rng(81)
    for fam in FAMS:
        obs, ident, rot, truth, _ = corrupt(fam, rng, 3, 0)
        assert fam.decode(obs, DecodeParams(max_errors=3)).id == ident
        d = fam.decode(obs, DecodeParams(max_errors=2))
        assert not d and d.reason
    with pytest.raises(ValueError):
        DecodeParams(max_errors=-1)


def test_failures_are_falsy_with_reasons():
    d = RUNE129.decode(np.full(43, -1))
    assert not d and "erasures" in d.reason and d.erasures == 43
    assert np.array_equal(d.corrected, np.full(43, -1))
    obs = np.roll(RUNE129.codeword(int(RUNE129.ids[0])), -3)
    obs[:30] = -1                                          # 30 erasures > d - 1
    assert not RUNE129.decode(obs)
    z = RUNE129.decode(np.zeros(43, int))
    assert not z and "constant" in z.reason
    o = RUNE43.decode(np.ones(43, int))
    assert not o and "constant" in o.reason


@pytest.mark.parametrize("bad", [np.zeros(42, int), np.full(43, 7), np.full(43, -2),
                                 np.full(43, 0.5), np.zeros((2, 43), int)])
def test_bad_input_raises(bad):
    with pytest.raises(ValueError):
        RUNE129.decode(bad)


def test_decode_many_matches_decode():
    rng = np.random.default_rng(82)
    batch = np.stack([corrupt(RUNE129, rng, 4, 6)[0] for _ in range(10)])
    many = RUNE129.decode_many(batch)
    assert [m.id for m in many] == [RUNE129.decode(b).id for b in batch]
    with pytest.raises(ValueError):
        RUNE129.decode_many(batch[0])


# ---- beyond capability ----------------------------------------------------------------------

@pytest.mark.parametrize("fam,cases", [
    (RUNE43, [(7, 0), (8, 0), (10, 0), (5, 4), (0, 13)]),
    (RUNE129, [(15, 0), (16, 0), (20, 0), (8, 14), (1, 28), (0, 30)]),
], ids=["rune43", "rune129"])
def test_beyond_capability_refuses_or_is_bounded(fam, cases):
    """Past 2t + e <= d - 1 the decoder may miscorrect, but only to a codeword that is the
    unique one within its radius of the observation (bounded-distance decoding)."""
    rng = np.random.default_rng(300 + fam.q)
    for t, e in cases:
        for _ in range(30):
            obs, ident, rot, truth, _ = corrupt(fam, rng, t, e)
            d = fam.decode(obs)
            if not d:
                assert d.reason and d.id == -1
                continue
            assert fam.is_codeword(d.corrected)
            known = obs >= 0
            assert np.count_nonzero(d.corrected[known] != obs[known]) == d.errors
            assert 2 * d.errors + d.erasures <= fam.d - 1
            d1, d2, _ = brute_force(fam, obs)
            assert d1 == d.errors and d2 > d1


def test_random_words_rarely_decode_and_never_inconsistently():
    rng = np.random.default_rng(83)
    for fam in FAMS:
        for _ in range(100):
            w = rng.integers(0, fam.q, size=43)
            d = fam.decode(w)
            if d:
                assert fam.is_codeword(d.corrected) and 2 * d.errors <= fam.d - 1
                assert fam.id_of(d.corrected) == d.id
