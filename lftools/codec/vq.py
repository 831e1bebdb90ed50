"""Tree-structured vector quantisation of uint8 block vectors (docs/design.md §6).

`TreeVQ` follows scikit-learn's estimator contract: ``__init__`` stores hyperparameters,
``fit(X)`` learns ``codebook_`` (K × dim uint8, the codebook that is stored) and the tree,
``transform(X)`` encodes by descending the tree, ``inverse_transform(idx)`` decodes.
``transform(X, search="full")`` is the reference: exhaustive search over the same codebook.

Distortion: weighted squared error ``Σ_d w_d (x_d − c_d)²`` over the components, with
``weights`` (dim,) (default all 1). k-means runs on ``x · sqrt(w)``, where this distortion
is plain squared Euclidean distance.

Trees (``strategy``):

- ``'mary'`` (default): an m-ary tree of k-means splits, ``levels`` deep (default 2). The
  root is KMeans(m) on a seeded training sample, m = ceil(K^(1/levels)) ≤ branching
  (128 for K = 16384); the K leaves are shared among its children in proportion to each
  child's distortion (k-means inertia; high-rate theory gives n_j ∝ D_j for large dim),
  capped at LEAF_CAP × the even share, and each child is split by one KMeans into its
  leaves. Leaves are numbered depth-first, so siblings are neighbours in the codebook and
  the tree shape is just the child counts.
- ``'greedy'``: a binary tree grown by splitting, one at a time, the leaf whose KMeans(2)
  split lowers the distortion most; it can stop anywhere (an unbalanced tree). Costs one
  KMeans(2) per node: meant for sweeps at small K.

Encoding descends from the root, at each node choosing the nearest child centroid; the last
step compares the rounded codewords themselves. With ``beam`` b > 1 each vector follows its
b nearest root children and keeps the best of the b leaves reached. Vectors are grouped by
node and each group is one matrix product (in chunks that bound memory), so the cost is
about m + b·K/m distances per vector instead of K (16384: ~384 instead of 16384).

Exactness: distances are computed as ``‖c‖²_w − 2 x·(w∘c)`` on values shifted by −128. With
integer weights and ``3 · 128² · Σw < 2**24`` every term is an integer below float32's exact
range, so the argmin is exact in float32 (dtype 'auto' picks float32 then, float64 otherwise).
Hence full search is the exact argmin and the tree's distortion can never be lower.

Results depend on ``random_state`` (training sample and k-means seeds) and on nothing else.
"""
from __future__ import annotations

import heapq
import math
import warnings

import numpy as np

LEAF_CAP = 2.0
"""A child of an m-ary split gets at most LEAF_CAP × (its parent's leaves / children): on the
benchmark head (533,872 vectors, K = 16384) a cap of 4 instead of 2 lowered the distortion by
0.3% and doubled the tree's encode time."""
SMALL_SPLIT = 1 << 24
"""k-means splits with points × clusters below this run on one thread (see _kmeans)."""
SHIFT = 128.0
"""Components are shifted by −SHIFT before distance products (halves their magnitude)."""
FULL_SEARCH_CHUNK_BYTES = 64 << 20
"""Memory for one chunk of full-search distances (rows × K floats)."""


class TreeVQ:
    """Tree-structured VQ of uint8 vectors; see the module docstring.

    Parameters
    ----------
    n_codewords : int, K (the codebook may come out smaller: never more codewords than
        distinct training vectors).
    strategy : 'mary' | 'greedy'.
    branching : most children of an inner split for 'mary'.
    levels : depth of the 'mary' tree; a node with k leaves and L levels below splits into
        ceil(k^(1/L)) children (≤ branching): 16384 → 128 × ~128.
    weights : (dim,) non-negative distortion weights, or None for all ones.
    beam : root children each vector follows down the tree (1 = plain descent); the best
        of the `beam` leaves reached is kept. Costs (beam − 1) × ~K/m more distances.
        Measured on the Head-sized sphere at K = 16384 (formats/compressed.md): field PSNR
        below full search by 0.16 dB (beam 1), 0.05 (2), 0.02 (3); 2 is the default.
    train_size : vectors in the seeded training sample (all when fewer).
    max_iter, tol : k-means iterations and tolerance (sklearn.cluster.KMeans).
    init_trials : candidates per centre in k-means++ seeding (None: sklearn's 2 + log k).
    init_size : k-means++ seeds from a seeded subsample of at most this many points (and at
        least 4k); Lloyd iterations then use all of them.
    random_state : int seed; fit is deterministic given it.
    dtype : 'auto' | 'float32' | 'float64' for encoding distances (see module docstring).
    """

    def __init__(self, n_codewords: int = 16384, *, strategy: str = "mary", branching: int = 128, levels: int = 2, weights=None,
                 beam: int = 2, train_size: int = 524288, max_iter: int = 20, tol: float = 1e-4,
                 init_trials: int | None = None, init_size: int = 32768, random_state: int = 0, dtype: str = "auto"):
        self.n_codewords = n_codewords
        self.strategy = strategy
        self.branching = branching
        self.levels = levels
        self.weights = weights
        self.beam = beam
        self.train_size = train_size
        self.max_iter = max_iter
        self.tol = tol
        self.init_trials = init_trials
        self.init_size = init_size
        self.random_state = random_state
        self.dtype = dtype

    # -- sklearn plumbing ----------------------------------------------------------------

    def get_params(self, deep: bool = True) -> dict:
        return {k: getattr(self, k) for k in ("n_codewords", "strategy", "branching", "levels", "weights", "beam", "train_size",
                                              "max_iter", "tol", "init_trials", "init_size", "random_state", "dtype")}

    def set_params(self, **params):
        for k, v in params.items():
            if k not in self.get_params():
                raise ValueError(f"TreeVQ has no parameter {k!r}")
            setattr(self, k, v)
        return self

    def __repr__(self):
        return f"TreeVQ(n_codewords={self.n_codewords}, strategy={self.strategy!r}, branching={self.branching})"

    # -- fit -----------------------------------------------------------------------------

    def training_rows(self, n: int, rng=None) -> np.ndarray | None:
        """The sorted rows of n vectors that `fit` trains on (a seeded sample of train_size
        of them), None when it trains on all n; rng: the fit's generator (default: a new one
        seeded with random_state, as fit starts)."""
        rng = np.random.default_rng(self.random_state) if rng is None else rng
        return np.sort(rng.choice(n, size=int(self.train_size), replace=False)) if n > self.train_size else None

    def fit(self, X, y=None, *, sampled_from: int | None = None):
        """Learn the codebook and the tree from (N, dim) vectors with values in [0, 255].

        sampled_from: X is already the training sample of that many vectors (their rows
        `training_rows(sampled_from)`, or all of them), gathered by a caller that never holds
        them all (lftools.codec.stream); the fit is the one of the whole set."""
        X = np.asarray(X)
        if X.ndim != 2:
            raise ValueError(f"X must be (N, dim), got shape {X.shape}")
        if self.strategy not in ("mary", "greedy"):
            raise ValueError(f"strategy must be 'mary' or 'greedy', got {self.strategy!r}")
        if int(self.n_codewords) < 1:
            raise ValueError("n_codewords must be >= 1")
        if self.strategy == "mary" and (int(self.branching) < 2 or int(self.levels) < 1):
            raise ValueError("branching must be >= 2 and levels >= 1")
        n, dim = X.shape
        w = np.ones(dim) if self.weights is None else np.asarray(self.weights, np.float64).reshape(-1)
        if w.shape != (dim,) or (w < 0).any() or not np.isfinite(w).all():
            raise ValueError(f"weights must be {dim} finite non-negative numbers")
        self.weights_ = w
        self.n_features_in_ = dim
        rng = np.random.default_rng(self.random_state)
        rows = self.training_rows(n if sampled_from is None else int(sampled_from), rng)
        sample = X if rows is None or sampled_from is not None else X[rows]
        # Identical vectors (flat regions, padding) are common: fit on distinct ones with counts.
        uniq, counts = (np.unique(sample, axis=0, return_counts=True) if len(sample)
                        else (sample.reshape(0, dim), np.zeros(0, np.int64)))
        sw = np.sqrt(w)
        Z = uniq.astype(np.float64) * sw  # k-means space
        self._seeds = np.random.default_rng(rng.integers(1 << 62))
        self._sw = sw
        if len(uniq) == 0:
            self.codebook_ = np.zeros((0, dim), np.uint8)
            self.children_ = [np.zeros(0, np.int64)]
            self.centroids_ = np.zeros((1, dim))
            self.leaf_ = np.array([-1])
        elif self.strategy == "mary":
            self._fit_mary(Z, counts.astype(np.float64), uniq)
        else:
            self._fit_greedy(Z, counts.astype(np.float64), uniq)
        del self._seeds, self._sw
        self.n_codewords_ = len(self.codebook_)
        self._prepare()
        return self

    def _kmeans(self, Z, cw, k):
        from sklearn.cluster import KMeans, kmeans_plusplus

        from threadpoolctl import threadpool_limits

        seed = int(self._seeds.integers(1 << 31))
        Z32 = Z.astype(np.float32)
        # Small splits run single-threaded: their many small BLAS/OpenMP calls gain nothing
        # from a second thread and lose much to thread hand-offs on a shared machine.
        limit = 1 if len(Z32) * k < SMALL_SPLIT else None
        with warnings.catch_warnings(), threadpool_limits(limits=limit):
            # Fewer distinct points than clusters cannot happen here (guarded); duplicate
            # centres after an empty-cluster relocation are dropped by the caller.
            warnings.simplefilter("ignore")
            # Seeding and Lloyd in float32 (half the memory traffic of float64; the data are
            # 8-bit). init_trials None is sklearn's 2 + log k candidates a centre: 1 was 6%
            # worse in distortion on the Head-sized sphere, for no time saved at depth 2.
            # Seed from at most `init_size` points (k-means++ makes k passes over its input,
            # Lloyd makes max_iter; at the root the seeding dominated and, in small BLAS calls,
            # slowed 10x when other jobs shared the cores).
            n_init_pts = max(int(self.init_size), 4 * k)
            if len(Z32) > n_init_pts:
                pick = np.sort(np.random.default_rng(seed).choice(len(Z32), n_init_pts, replace=False))
                init, _ = kmeans_plusplus(Z32[pick], k, sample_weight=cw[pick], random_state=seed, n_local_trials=self.init_trials)
            else:
                init, _ = kmeans_plusplus(Z32, k, sample_weight=cw, random_state=seed, n_local_trials=self.init_trials)
            km = KMeans(n_clusters=k, init=init, n_init=1, max_iter=int(self.max_iter), tol=float(self.tol), random_state=seed)
            labels = km.fit_predict(Z32, sample_weight=cw)
        return km.cluster_centers_.astype(np.float64), labels

    def _new_node(self, centroid):
        self._nodes_c.append(centroid)
        self._nodes_ch.append([])
        self._nodes_leaf.append(-1)
        return len(self._nodes_c) - 1

    def _make_leaf(self, node, center_z):
        # The stored codeword: back to component space, rounded; the leaf's centroid for
        # the descent is that rounded codeword (encode against what is stored).
        code = np.clip(np.rint(center_z / np.where(self._sw > 0, self._sw, 1.0)), 0, 255).astype(np.uint8)
        self._codes.append(code)
        self._nodes_leaf[node] = len(self._codes) - 1
        self._nodes_c[node] = code.astype(np.float64) * self._sw

    def _leaves_exact(self, parent, Z):
        for z in Z:
            self._nodes_ch[parent].append(self._new_node(z))
            self._make_leaf(self._nodes_ch[parent][-1], z)

    def _fit_mary(self, Z, cw, uniq):
        self._nodes_c, self._nodes_ch, self._nodes_leaf, self._codes = [], [], [], []
        root = self._new_node(np.average(Z, axis=0, weights=cw))
        stack = [(root, Z, cw, min(int(self.n_codewords), len(Z)), int(self.levels))]
        # Depth-first (stack, children pushed in reverse) so that leaves come out in DFS order.
        while stack:
            node, Zn, cn, k, levels = stack.pop()
            if k >= len(Zn) and (levels <= 1 or len(Zn) <= int(self.branching)):
                self._leaves_exact(node, Zn)  # as many leaves as distinct points: the points
                continue
            k = min(k, len(Zn))  # more: split anyway, so a big exact codebook is still a tree
            if k == 1:
                child = self._new_node(np.average(Zn, axis=0, weights=cn))
                self._nodes_ch[node].append(child)
                self._make_leaf(child, self._nodes_c[child])
                continue
            # The last level splits straight into the k leaves; a higher one into
            # m = ceil(k^(1/levels)) children (at most `branching`): 128 × 128 for 16384.
            m = k if levels <= 1 else min(int(self.branching), k, max(2, math.ceil(k ** (1.0 / levels) - 1e-9)))
            centers, labels = self._kmeans(Zn, cn, m)
            present = np.unique(labels)  # empty clusters are dropped
            groups = [(centers[j], Zn[labels == j], cn[labels == j]) for j in present]
            if m == k:  # leaf level
                for c, _, _ in groups:
                    child = self._new_node(c)
                    self._nodes_ch[node].append(child)
                    self._make_leaf(child, c)
                continue
            # Leaves go where the distortion is (∝ child inertia), at most LEAF_CAP × the
            # even share, so that no child's final split (and its encoding) grows unbounded.
            cap = max(1, int(LEAF_CAP * k / len(groups))) if k < len(Zn) else len(Zn)  # exact: every point a leaf
            share = _allocate(k, [float((cc * ((zz - c) ** 2).sum(axis=1)).sum()) for c, zz, cc in groups],
                              [min(len(zz), cap) for _, zz, _ in groups])
            todo = []
            for (c, zz, cc), kj in zip(groups, share):
                child = self._new_node(c)
                self._nodes_ch[node].append(child)
                todo.append((child, zz, cc, kj, levels - 1))
            stack.extend(reversed(todo))
        self._finish()

    def _fit_greedy(self, Z, cw, uniq):
        self._nodes_c, self._nodes_ch, self._nodes_leaf, self._codes = [], [], [], []
        root = self._new_node(np.average(Z, axis=0, weights=cw))
        members = {root: (Z, cw)}
        heap, tick = [], 0

        def trial(node):
            nonlocal tick
            Zn, cn = members[node]
            if len(Zn) < 2:
                return
            centers, labels = self._kmeans(Zn, cn, 2)
            if len(np.unique(labels)) < 2:
                return
            sse0 = float((cn * ((Zn - self._nodes_c[node]) ** 2).sum(axis=1)).sum())
            sse1 = sum(float((cn[labels == j] * ((Zn[labels == j] - centers[j]) ** 2).sum(axis=1)).sum()) for j in (0, 1))
            heapq.heappush(heap, (-(sse0 - sse1), tick, node, centers, labels))
            tick += 1

        trial(root)
        leaves = 1
        while leaves < int(self.n_codewords) and heap:
            _, _, node, centers, labels = heapq.heappop(heap)
            Zn, cn = members.pop(node)
            for j in (0, 1):
                child = self._new_node(centers[j])
                self._nodes_ch[node].append(child)
                members[child] = (Zn[labels == j], cn[labels == j])
                trial(child)
            leaves += 1
        self._nodes_c = [np.average(members[i][0], axis=0, weights=members[i][1]) if i in members else c
                         for i, c in enumerate(self._nodes_c)]
        # Number the leaves depth-first.
        order = [root]
        while order:
            node = order.pop()
            if self._nodes_ch[node]:
                order.extend(reversed(self._nodes_ch[node]))
            else:
                self._make_leaf(node, self._nodes_c[node])
        if not self._nodes_ch[root]:  # a single codeword: the root's one child
            child = self._new_node(self._nodes_c[root])
            self._nodes_ch[root].append(child)
            self._nodes_leaf[child] = self._nodes_leaf[root]
            self._nodes_leaf[root] = -1
        self._finish()

    def _finish(self):
        self.codebook_ = np.array(self._codes, np.uint8).reshape(len(self._codes), -1)
        self.centroids_ = np.array(self._nodes_c, np.float64)  # k-means space; leaves: rounded codewords
        self.children_ = [np.array(c, np.int64) for c in self._nodes_ch]
        self.leaf_ = np.array(self._nodes_leaf, np.int64)
        del self._nodes_c, self._nodes_ch, self._nodes_leaf, self._codes

    # -- tree shape ----------------------------------------------------------------------

    @property
    def tree_shape_(self) -> np.ndarray:
        """(nodes,) int: the number of children of each node in depth-first preorder (0 =
        leaf); leaves in that order are codewords 0..K-1. The whole tree shape in a few
        hundred bytes (stored for provenance; decoding needs only the codebook)."""
        out, stack = [], [0]
        while stack:
            node = stack.pop()
            out.append(len(self.children_[node]))
            stack.extend(reversed(self.children_[node].tolist()))
        return np.array(out, np.int64)

    @property
    def depth_(self) -> int:
        def d(node):
            ch = self.children_[node]
            return 0 if len(ch) == 0 else 1 + max(d(int(c)) for c in ch)
        return d(0)

    # -- encode / decode -----------------------------------------------------------------

    def _prepare(self):
        w = self.weights_
        integral = np.all(np.equal(np.mod(w, 1), 0))
        exact32 = integral and 3 * SHIFT ** 2 * float(w.sum()) < 2 ** 24
        self._dt = np.float32 if (self.dtype == "float32" or (self.dtype == "auto" and exact32)) else np.float64
        # Per node: its children's centroids in component space, weighted and shifted.
        sw = np.sqrt(w)
        safe = np.where(sw > 0, sw, 1.0)
        comp = self.centroids_ / safe  # component space
        comp[self.leaf_ >= 0] = self.codebook_[self.leaf_[self.leaf_ >= 0]]
        self._child_w, self._child_n2 = [], []
        for ch in self.children_:
            c = comp[ch] - SHIFT
            self._child_w.append((c * w).astype(self._dt))
            self._child_n2.append((c * c * w).sum(axis=1).astype(self._dt))
        cb = self.codebook_.astype(np.float64) - SHIFT
        self._cb_w = (cb * w).astype(self._dt)
        self._cb_n2 = (cb * cb * w).sum(axis=1).astype(self._dt)

    def _check(self, X):
        X = np.asarray(X)
        if X.ndim != 2 or X.shape[1] != self.n_features_in_:
            raise ValueError(f"X must be (N, {self.n_features_in_}), got shape {X.shape}")
        if len(X) and self.n_codewords_ == 0:
            raise ValueError("the codebook is empty (fitted on no vectors)")
        return X

    def transform(self, X, *, search: str = "tree") -> np.ndarray:
        """(N, dim) vectors → (N,) int64 codeword indices; search 'tree' (descent) or 'full'."""
        X = self._check(X)
        if search == "full":
            return self._full(X)
        if search != "tree":
            raise ValueError(f"search must be 'tree' or 'full', got {search!r}")
        Xs = X.astype(self._dt) - self._dt(SHIFT)
        beam = max(1, min(int(self.beam), len(self.children_[0])))
        if beam == 1 or len(X) == 0:
            return self.leaf_[self._descend(Xs, np.zeros(len(X), np.int64), np.arange(len(X)))]
        # Beam at the root: each vector follows its `beam` nearest root children; column 0 is
        # the plain descent's choice.
        top = self._nearest(Xs, np.arange(len(X)), 0, beam)
        rows = np.repeat(np.arange(len(X)), beam)
        node = self.children_[0][top.reshape(-1)]
        leaf = self.leaf_[self._descend(Xs, node, rows)]
        cand = leaf.reshape(len(X), beam)
        # Exact final choice among the candidates, with the same arithmetic as full search.
        d = np.stack([self._cb_n2[cand[:, j]] - 2 * np.einsum("nd,nd->n", Xs, self._cb_w[cand[:, j]]) for j in range(beam)], axis=1)
        return cand[np.arange(len(X)), np.argmin(d, axis=1)]

    def _nearest(self, Xs, rows, nd: int, k: int = 1) -> np.ndarray:
        """For vectors Xs[rows], the positions of the k nearest children of node nd, nearest
        first ((len(rows),) for k = 1, else (len(rows), k)); in chunks that bound the
        distance matrix to FULL_SEARCH_CHUNK_BYTES."""
        cw, n2 = self._child_w[nd], self._child_n2[nd]
        step = max(1, FULL_SEARCH_CHUNK_BYTES // (max(1, len(cw)) * np.dtype(self._dt).itemsize))
        out = np.empty((len(rows), k), np.int64)
        for a in range(0, len(rows), step):
            score = n2[None, :] - 2 * (Xs[rows[a:a + step]] @ cw.T)
            r = np.arange(len(score))
            for j in range(k):  # repeated argmin: cheaper than a partition for k of 2 or 3
                out[a:a + step, j] = np.argmin(score, axis=1)
                if j + 1 < k:
                    score[r, out[a:a + step, j]] = np.inf
        return out[:, 0] if k == 1 else out

    def _descend(self, Xs, node, rows) -> np.ndarray:
        """Greedy descent of paths (node[i] for vector rows[i]) to leaves; returns leaf nodes."""
        node = node.copy()
        active = np.flatnonzero(self.leaf_[node] < 0)
        while len(active):
            order = np.argsort(node[active], kind="stable")
            act = active[order]
            nodes = node[act]
            starts = np.flatnonzero(np.r_[True, nodes[1:] != nodes[:-1]])
            ends = np.r_[starts[1:], len(act)]
            for a, b in zip(starts, ends):
                nd = int(nodes[a])
                sel = act[a:b]
                if len(self.children_[nd]) == 1:
                    node[sel] = self.children_[nd][0]
                    continue
                node[sel] = self.children_[nd][self._nearest(Xs, rows[sel], nd)]
            active = act[self.leaf_[node[act]] < 0]
        return node

    def _full(self, X) -> np.ndarray:
        k = max(1, self.n_codewords_)
        rows = max(1, FULL_SEARCH_CHUNK_BYTES // (k * np.dtype(self._dt).itemsize))
        out = np.empty(len(X), np.int64)
        for a in range(0, len(X), rows):
            xs = X[a:a + rows].astype(self._dt) - self._dt(SHIFT)
            out[a:a + rows] = np.argmin(self._cb_n2[None, :] - 2 * (xs @ self._cb_w.T), axis=1)
        return out

    def inverse_transform(self, idx) -> np.ndarray:
        """(N,) codeword indices → (N, dim) uint8 codewords."""
        return self.codebook_[np.asarray(idx, np.int64)]

    def fit_transform(self, X, y=None, **kw):
        return self.fit(X).transform(X, **kw)

    def distortion(self, X, idx) -> np.ndarray:
        """(N,) float64 weighted squared error of each vector against its codeword."""
        d = np.asarray(X, np.float64) - self.codebook_[np.asarray(idx, np.int64)]
        return (d * d * self.weights_).sum(axis=1)


def _allocate(k: int, sse: list, sizes: list) -> list:
    """Share k leaves among children in proportion to their distortion (largest remainder),
    at least 1 each and at most the child's number of distinct points."""
    sse = np.asarray(sse, np.float64)
    cap = np.asarray(sizes, np.int64)
    share = np.minimum(np.ones(len(cap), np.int64), cap)
    left = k - int(share.sum())
    while left > 0:
        room = cap - share
        open_ = room > 0
        if not open_.any():
            break
        wts = np.where(open_, sse, 0.0)
        if wts.sum() <= 0:
            wts = open_.astype(np.float64)
        ideal = wts / wts.sum() * left
        add = np.minimum(np.floor(ideal).astype(np.int64), room)
        if add.sum() == 0:  # hand out the remainder one by one, largest fraction first
            frac = np.where(open_, ideal - np.floor(ideal), -1.0)
            for j in np.argsort(-frac, kind="stable")[:left]:
                if room[j] > 0:
                    add[j] += 1
        share += add
        left = k - int(share.sum())
    return share.tolist()
