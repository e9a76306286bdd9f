"""RUNE-Tag cyclic codes: fields, codebooks, ids, alignment and decoding (section 2.3 of [1]).

Public API::

    RUNE43, RUNE129                  # CodeFamily instances; get_family("rune43" | "rune129")
    fam.name, fam.n, fam.q, fam.layers, fam.k, fam.d, fam.generator, fam.ids
    fam.codeword(id), fam.encode_message(index), fam.canonical(word), fam.id_of(word)
    fam.original_id(id), fam.decode(observed, params=None) -> Decoding, fam.decode_many(obs)
    fam.symbol_layers(s), fam.symbol_from_layers(present)
    DecodeParams, Decoding

See docs/coding.md for the derivations, the id numbering, the rotation convention and the
evidence a :class:`Decoding` carries.

References
----------
.. [1] Bergamasco et al., "An Accurate and Robust Artificial Marker based on Cyclic Codes",
   IEEE TPAMI 38(12), 2016.
"""

from .codes import FAMILY_NAMES, RUNE43, RUNE129, CodeFamily, get_family
from .decode import DecodeParams, Decoding, nearest_codewords

__all__ = [
    "CodeFamily",
    "RUNE43",
    "RUNE129",
    "FAMILY_NAMES",
    "get_family",
    "DecodeParams",
    "Decoding",
    "nearest_codewords",
]
