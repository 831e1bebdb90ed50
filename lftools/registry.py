"""Names → implementations, so that a config names a method and a benchmark sweeps over them.

Quantizers are factories ``f(n_codewords, *, weights, random_state, **params)`` returning an
unfitted scikit-learn-style estimator (fit / transform(X, search=...) / inverse_transform,
``codebook_``); entropy coders are classes with ``encode(symbols, counts) -> bytes`` and
``decode(data, n, counts)`` (lftools.codec.entropy).
"""
from __future__ import annotations

from lftools.codec.entropy import CODERS

QUANTIZERS = {}


def register_quantizer(name: str):
    """Decorator: register a quantizer factory under `name`."""
    def deco(f):
        QUANTIZERS[name] = f
        return f
    return deco


@register_quantizer("tree")
def _tree(n_codewords, *, weights=None, random_state=0, **params):
    """m-ary tree of k-means splits (TreeVQ strategy='mary'; 128 x ~128 leaves, beam 2)."""
    from lftools.codec.vq import TreeVQ

    return TreeVQ(n_codewords, strategy="mary", weights=weights, random_state=random_state, **params)


@register_quantizer("tree-greedy")
def _tree_greedy(n_codewords, *, weights=None, random_state=0, **params):
    """Binary tree grown by the largest distortion decrease (TreeVQ strategy='greedy')."""
    from lftools.codec.vq import TreeVQ

    return TreeVQ(n_codewords, strategy="greedy", weights=weights, random_state=random_state, **params)


def make_quantizer(name: str, n_codewords: int, **kw):
    try:
        factory = QUANTIZERS[name]
    except KeyError:
        raise ValueError(f"unknown quantizer {name!r} (known: {', '.join(QUANTIZERS)})") from None
    return factory(n_codewords, **kw)


def make_coder(name: str):
    try:
        return CODERS[name]()
    except KeyError:
        raise ValueError(f"unknown entropy coder {name!r} (known: {', '.join(CODERS)})") from None


def _numba_renderer():
    from lftools.render.numba_engine import FastRenderer

    return FastRenderer


def _numpy_renderer():
    from lftools.render.reference import LightFieldRenderer

    return LightFieldRenderer


RENDERERS = {"numba": _numba_renderer, "numpy": _numpy_renderer}
"""Light field render engines: name → a function returning the class (imported lazily)."""
