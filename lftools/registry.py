"""Names → implementations, so that a config names a method and a benchmark sweeps over them.

A leaf: it imports no implementation. Each entry is a dotted path ``module:attribute``,
imported on first use, so the registry cannot close an import cycle (an engine module may
import the reference renderer that asks the registry for engines).

Quantizers are estimator classes built as ``cls(n_codewords, weights=..., random_state=...,
**preset, **params)``: unfitted, scikit-learn-style (fit / transform(X, search=...) /
inverse_transform, ``codebook_``). Renderers are classes ``cls(fields, object_models,
ambient, options)`` with ``render(frame) -> RenderResult``.
"""
from __future__ import annotations

from importlib import import_module

QUANTIZERS: dict[str, tuple[str, dict]] = {
    "tree": ("lftools.codec.vq:TreeVQ", {"strategy": "mary"}),
    "tree-greedy": ("lftools.codec.vq:TreeVQ", {"strategy": "greedy"}),
}
"""Quantizer name → (class path, preset parameters): 'tree' is the m-ary tree of k-means
splits (128 × ~128 leaves, beam 2); 'tree-greedy' a binary tree grown by the largest
distortion decrease."""

RENDERERS: dict[str, str] = {
    "numba": "lftools.render.numba_engine:FastRenderer",
    "numpy": "lftools.render.reference:LightFieldRenderer",
}
"""Light field render engines: 'numba' (fast) and 'numpy' (the reference it is tested against)."""


def register_quantizer(name: str, path: str, **preset) -> None:
    """Make `name` build the estimator class at `path` ('module:Class') with `preset`."""
    QUANTIZERS[name] = (path, preset)


def register_renderer(name: str, path: str) -> None:
    """Make `name` an engine: the renderer class at `path` ('module:Class')."""
    RENDERERS[name] = path


def resolve(path: str):
    """The object at a dotted 'module:attribute' path."""
    module, _, attr = path.partition(":")
    return getattr(import_module(module), attr)


def _lookup(table: dict, kind: str, name: str):
    try:
        return table[name]
    except KeyError:
        raise ValueError(f"unknown {kind} {name!r} (known: {', '.join(table)})") from None


def make_quantizer(name: str, n_codewords: int, *, weights=None, random_state=0, **params):
    """An unfitted quantizer by registry name."""
    path, preset = _lookup(QUANTIZERS, "quantizer", name)
    return resolve(path)(n_codewords, weights=weights, random_state=random_state, **{**preset, **params})


def renderer_class(name: str):
    """The light field renderer class by engine name."""
    return resolve(_lookup(RENDERERS, "render engine", name))
