"""Mountain-method clustering (Yager & Filev 1994), subtractive clustering (Chiu 1994), Fuzzy C-Means.

The mountain method [YF94] builds a density-like "mountain" over a set of
candidate cluster centres (a grid of nodes over the data's bounding box, or
any user-given set) and peels off cluster centres one at a time:

- mountain function, [YF94] eq. (1):  ``M_1(N) = sum_k exp(-alpha * d(x_k, N))``
- destruction, [YF94] eq. (2):
  ``M_k(N) = max(M_{k-1}(N) - M*_{k-1} * exp(-beta * d(N*_{k-1}, N)), 0)``
  where ``N*_{k-1}`` is the node of the highest value ``M*_{k-1}`` of ``M_{k-1}``;
- stop when ``M*_1 / M*_k > delta`` or after ``max_centers`` centres.

``d`` is the p-norm distance ``||x - N||_p`` (p = 1 or 2). The exponent of
[YF94] is the distance itself, not its square (``kernel="distance"``, the
default). The Gaussian variant with the squared distance used by much of the
later literature, and by Chiu's subtractive clustering, is ``kernel="squared"``
(``exp(-alpha * ||x - N||_p^2)``).

Ties. The centre of step k is the node of lowest flat index (C order over the
grid, i.e. lexicographically smallest ``(i_1, ..., i_s)``; for a candidate set,
the lowest row) among the nodes whose value is within ``tie_rtol * M*_k`` of
the maximum ``M*_k``. The tolerance makes the choice independent of the
summation order (and thus of the order of the points), which changes the
values by rounding only.

Speed: the mountain function is evaluated by :mod:`calgraph.perception.mountain.exact`
(chunked BLAS, separable tensor contraction) or, with ``mode="approx"``, by
:mod:`calgraph.perception.mountain.fft` (cloud-in-cell binning + FFT, with a reported error bound).

References
----------
[YF94] R. R. Yager, D. P. Filev, "Approximate clustering via the mountain
       method", IEEE Trans. Systems, Man, and Cybernetics 24(8):1279-1284, 1994.
[Chiu94] S. L. Chiu, "Fuzzy model identification based on cluster estimation",
       J. Intelligent and Fuzzy Systems 2(3):267-278, 1994.
[Bez81] J. C. Bezdek, "Pattern Recognition with Fuzzy Objective Function
       Algorithms", Plenum, 1981 (FCM, objective J_m).
"""

from __future__ import annotations

import math
from collections.abc import Sequence

import numpy as np
from numpy.typing import ArrayLike, NDArray

from calgraph.estimation.errors import DegenerateError, InputError
from calgraph.perception.mountain.checks import FloatArray, _as_points, _check_norm, _kernel_exponent, _positive
from calgraph.perception.mountain.exact import grid_mountain, kernel_sums
from calgraph.perception.mountain.fft import approx_mountain
from calgraph.perception.mountain.grids import _check_axes, grid_axes, grid_nodes
from calgraph.perception.mountain.parameters import suggest_parameters

__all__ = ["MountainClustering", "SubtractiveClustering", "FuzzyCMeans", "fcm_memberships", "fcm_objective"]

# ----------------------------------------------------------------------------- the mountain method


def _pick(values: FloatArray, tie_rtol: float) -> int:
    top = float(values.max())
    return int(np.flatnonzero(values >= top - tie_rtol * abs(top))[0])


class MountainClustering:
    """The mountain method of Yager & Filev (1994), scikit-learn style.

    Parameters
    ----------
    n_nodes
        nodes per axis r (or (r_1, ..., r_s)) of the uniform grid over the bounding box
        (or ``bounds``); ignored when ``axes`` or ``candidates`` is given.
    bounds
        (s, 2) ``(lo, hi)`` rows, or None for the data's bounding box.
    axes
        explicit (possibly non-uniform) node coordinates per axis.
    candidates
        (m, s) arbitrary candidate centres instead of a grid.
    alpha, beta
        kernel rates (> 0) of the mountain and of the destruction; None: :func:`suggest_parameters`.
    delta
        stop when ``M*_1 / M*_k > delta``; None: no ratio test; ``"auto"``: the background rule
        of :func:`suggest_parameters`.
    max_centers
        at most this many centres.
    p, kernel
        distance ``||.||_p`` (1 or 2) and whether the exponent is the distance (paper) or its square.
    mode
        "exact" or "approx" (uniform grids only; FFT convolution, see :func:`approx_mountain`).
    refine, approx_tol
        fine-grid factor of the approximate mode (None: the smallest whose error bound,
        relative to max M_1, is at most ``approx_tol``).
    tie_rtol
        relative tolerance for ties (the lowest flat node index wins).

    Attributes
    ----------
    cluster_centers_ : (k, s) centres, in selection order.
    peaks_ : (k,) ``M*_1, M*_2, ...`` (the value of each centre's mountain when it was selected).
    center_indices_ : (k,) flat node indices of the centres.
    nodes_ : (m, s) candidate nodes; ``grid_axes_`` list of axes, or None for a candidate set.
    mountains_ : list of k arrays, the mountain before each destruction step
        (grid shape (r_1, ..., r_s), or (m,) for a candidate set).
    alpha_, beta_, delta_ : the values used.
    error_bound_ : bound on max |M_1 - exact M_1| (0.0 in exact mode);
        ``relative_error_bound_`` the same relative to max M_1.
    stop_reason_ : "delta", "max_centers" or "exhausted".
    """

    def __init__(
        self,
        n_nodes: int | Sequence[int] = 10,
        *,
        bounds: ArrayLike | None = None,
        axes: Sequence[ArrayLike] | None = None,
        candidates: ArrayLike | None = None,
        alpha: float | None = None,
        beta: float | None = None,
        delta: float | str | None = "auto",
        max_centers: int = 10,
        p: int = 2,
        kernel: str = "distance",
        mode: str = "exact",
        refine: int | None = None,
        approx_tol: float = 1e-3,
        tie_rtol: float = 1e-12,
    ) -> None:
        self.n_nodes = n_nodes
        self.bounds = bounds
        self.axes = axes
        self.candidates = candidates
        self.alpha = alpha
        self.beta = beta
        self.delta = delta
        self.max_centers = max_centers
        self.p = p
        self.kernel = kernel
        self.mode = mode
        self.refine = refine
        self.approx_tol = approx_tol
        self.tie_rtol = tie_rtol

    def fit(self, X: ArrayLike, y: object = None) -> MountainClustering:
        """Find the centres of ``X`` (n, s). Returns self."""
        P = _as_points(X)
        s = P.shape[1]
        _check_norm(self.p, self.kernel)
        if self.mode not in ("exact", "approx"):
            raise InputError(f"mode must be 'exact' or 'approx', got {self.mode!r}", field="mode")
        if int(self.max_centers) < 1:
            raise InputError(f"max_centers must be >= 1, got {self.max_centers}", field="max_centers")
        q = _kernel_exponent(self.kernel)
        rule = None
        if self.alpha is None or self.beta is None or self.delta == "auto":
            rule = suggest_parameters(P, p=self.p, kernel=self.kernel)
        alpha = _positive(rule.alpha if self.alpha is None else self.alpha, "alpha")  # type: ignore[union-attr]
        beta = _positive(rule.beta if self.beta is None else self.beta, "beta")  # type: ignore[union-attr]

        if self.candidates is not None:
            nodes = _as_points(self.candidates, "candidates")
            if nodes.shape[1] != s:
                raise InputError(f"candidates have {nodes.shape[1]} coordinates, points {s}", field="candidates")
            axes = None
            shape: tuple[int, ...] = (nodes.shape[0],)
        else:
            axes = (
                _check_axes(self.axes, s) if self.axes is not None else grid_axes(P, self.n_nodes, bounds=self.bounds)
            )
            nodes = grid_nodes(axes)
            shape = tuple(a.size for a in axes)

        self.error_bound_ = 0.0
        self.relative_error_bound_ = 0.0
        if self.mode == "approx":
            if axes is None:
                raise InputError("approximate mode needs a uniform grid, not a candidate set", field="mode")
            res = approx_mountain(
                P, axes, alpha, p=self.p, kernel=self.kernel, refine=self.refine, tol=float(self.approx_tol)
            )
            M = res.mountain.ravel()
            self.error_bound_ = res.max_error_bound
            self.relative_error_bound_ = res.relative_error_bound
        elif axes is not None:
            M = grid_mountain(P, axes, alpha, p=self.p, kernel=self.kernel).ravel()
        else:
            M = kernel_sums(P, nodes, alpha, p=self.p, kernel=self.kernel)

        if self.delta is None:
            delta = math.inf
        elif self.delta == "auto":
            delta = max(1.0, float(M.max()) / (2.0 * rule.background))  # type: ignore[union-attr]
        else:
            delta = _positive(float(self.delta), "delta")

        centers: list[FloatArray] = []
        peaks: list[float] = []
        idxs: list[int] = []
        mountains: list[FloatArray] = []
        self.stop_reason_ = "max_centers"
        while len(centers) < int(self.max_centers):
            i = _pick(M, self.tie_rtol)
            peak = float(M[i])
            if peak <= 0.0:
                self.stop_reason_ = "exhausted"
                break
            if peaks and peaks[0] / peak > delta:
                self.stop_reason_ = "delta"
                break
            centers.append(nodes[i].copy())
            peaks.append(peak)
            idxs.append(i)
            mountains.append(M.reshape(shape).copy())
            # destruction, [YF94] eq. (2)
            M = np.maximum(M - peak * _node_kernel(nodes, nodes[i], beta, self.p, q), 0.0)

        self.cluster_centers_ = np.array(centers).reshape(-1, s)
        self.peaks_ = np.array(peaks)
        self.center_indices_ = np.array(idxs, dtype=int)
        self.nodes_ = nodes
        self.grid_axes_ = axes
        self.mountains_ = mountains
        self.residual_mountain_ = M.reshape(shape)
        self.alpha_, self.beta_, self.delta_ = alpha, beta, delta
        self.n_features_in_ = s
        return self

    def predict(self, X: ArrayLike) -> NDArray[np.int64]:
        """Index of the nearest centre (p-norm) for each row of ``X`` (n, s)."""
        P = _as_points(X)
        D = _pairwise(P, self.cluster_centers_, self.p)
        return np.argmin(D, axis=1)

    def fit_predict(self, X: ArrayLike, y: object = None) -> NDArray[np.int64]:
        return self.fit(X).predict(X)


def _node_kernel(nodes: FloatArray, center: FloatArray, rate: float, p: int, q: int) -> FloatArray:
    diff = nodes - center
    d = np.sqrt(np.einsum("ij,ij->i", diff, diff)) if p == 2 else np.abs(diff).sum(axis=1)
    return np.exp(-rate * d**q)


def _pairwise(X: FloatArray, C: FloatArray, p: int) -> FloatArray:
    """(n, c) p-norm distances by direct differences (c is small)."""
    if p == 2:
        return np.sqrt(_sqdist(X, C))
    return np.abs(X[:, None, :] - C[None, :, :]).sum(axis=2)


# ----------------------------------------------------------------------------- subtractive clustering


class SubtractiveClustering:
    """Chiu's subtractive clustering (1994): the data points are the candidate centres.

    Coordinates are scaled to the unit hypercube of the data's bounding box (as in [Chiu94])
    when ``normalize`` is True; ``ra`` is then a fraction of each axis' range.

    - potential ``P_i = sum_j exp(-a ||x_i - x_j||^2)``, ``a = 4 / ra^2``;
    - revision ``P_i <- P_i - P*_k exp(-b ||x_i - x*_k||^2)``, ``b = 4 / rb^2``, ``rb = squash * ra``;
    - the highest remaining potential ``P*_k`` is accepted if ``P*_k > accept_ratio P*_1``,
      ends the search if ``P*_k < reject_ratio P*_1``; in between it is accepted when
      ``d_min / ra + P*_k / P*_1 >= 1`` (``d_min``: distance to the nearest accepted centre),
      else its potential is set to 0 and the next highest is tried.

    Ties: lowest data index among values within ``tie_rtol`` of the maximum.

    Attributes
    ----------
    cluster_centers_ (k, s), center_indices_ (k,) data indices, potentials_ (k,) ``P*_k``,
    potential_ (n,) the initial potential.
    """

    def __init__(
        self,
        ra: float = 0.5,
        *,
        squash: float = 1.5,
        accept_ratio: float = 0.5,
        reject_ratio: float = 0.15,
        max_centers: int = 50,
        normalize: bool = True,
        tie_rtol: float = 1e-12,
    ) -> None:
        self.ra = ra
        self.squash = squash
        self.accept_ratio = accept_ratio
        self.reject_ratio = reject_ratio
        self.max_centers = max_centers
        self.normalize = normalize
        self.tie_rtol = tie_rtol

    def fit(self, X: ArrayLike, y: object = None) -> SubtractiveClustering:
        P = _as_points(X)
        ra = _positive(self.ra, "ra")
        rb = ra * _positive(self.squash, "squash")
        if not 0 <= self.reject_ratio <= self.accept_ratio <= 1:
            raise InputError(
                f"need 0 <= reject_ratio <= accept_ratio <= 1, got {self.reject_ratio}, {self.accept_ratio}",
                field="accept_ratio",
            )
        lo = P.min(axis=0)
        span = P.max(axis=0) - lo
        scale = np.where(span > 0, span, 1.0) if self.normalize else np.ones(P.shape[1])
        Z = (P - lo) / scale
        a, b = 4.0 / ra**2, 4.0 / rb**2
        pot = kernel_sums(Z, Z, a, p=2, kernel="squared")
        self.potential_ = pot.copy()
        first = None
        idx: list[int] = []
        peaks: list[float] = []
        while len(idx) < int(self.max_centers):
            i = _pick(pot, self.tie_rtol)
            pk = float(pot[i])
            if pk <= 0:
                break
            if first is None:
                first = pk
            if pk > self.accept_ratio * first:
                ok = True
            elif pk < self.reject_ratio * first:
                break
            else:
                dmin = float(np.sqrt(((Z[idx] - Z[i]) ** 2).sum(axis=1)).min()) if idx else math.inf
                ok = dmin / ra + pk / first >= 1.0
            if not ok:
                pot[i] = 0.0
                continue
            idx.append(i)
            peaks.append(pk)
            diff = Z - Z[i]
            pot = pot - pk * np.exp(-b * np.einsum("ij,ij->i", diff, diff))
            pot[i] = 0.0
        self.center_indices_ = np.array(idx, dtype=int)
        self.cluster_centers_ = P[self.center_indices_].reshape(-1, P.shape[1])
        self.potentials_ = np.array(peaks)
        self.n_features_in_ = P.shape[1]
        return self

    def predict(self, X: ArrayLike) -> NDArray[np.int64]:
        return np.argmin(_pairwise(_as_points(X), self.cluster_centers_, 2), axis=1)


# ----------------------------------------------------------------------------- fuzzy c-means


def _sqdist(X: FloatArray, V: FloatArray) -> FloatArray:
    """(n, c) squared Euclidean distances by direct differences."""
    diff = X[:, None, :] - V[None, :, :]
    return np.einsum("ijk,ijk->ij", diff, diff)


def fcm_memberships(X: ArrayLike, centers: ArrayLike, m: float = 2.0) -> FloatArray:
    """FCM memberships [Bez81]: ``u_ik = 1 / sum_j (d_ik / d_jk)^(2/(m-1))``, (n, c), rows sum to 1.

    A point on one or more centres belongs to them in equal shares (the limit of the formula).
    """
    P = _as_points(X)
    V = _as_points(centers, "centers")
    D2 = _sqdist(P, V)
    zero = D2 <= 0.0
    hit = zero.any(axis=1)
    # (d_ik^2 / min_j d_jk^2)^(-1/(m-1)): the row scale cancels and nothing overflows
    dmin = np.where(hit, 1.0, D2.min(axis=1))
    with np.errstate(divide="ignore"):
        W = (D2 / dmin[:, None]) ** (-1.0 / (m - 1.0))
    W[hit] = zero[hit].astype(float)
    return W / W.sum(axis=1, keepdims=True)


def fcm_objective(X: ArrayLike, centers: ArrayLike, U: ArrayLike, m: float = 2.0) -> float:
    """``J_m = sum_k sum_i u_ik^m ||x_k - v_i||^2`` [Bez81]."""
    P = _as_points(X)
    V = _as_points(centers, "centers")
    return float((np.asarray(U, dtype=float) ** m * _sqdist(P, V)).sum())


class FuzzyCMeans:
    """Fuzzy C-Means (Bezdek), alternating optimisation of J_m, vectorised.

    Parameters
    ----------
    n_clusters
        c (ignored when ``init`` is an array, whose rows are the initial centres).
    m
        fuzzifier > 1.
    init
        "random" (seeded random memberships) or a (c, s) array of centres, e.g. the
        mountain centres ``MountainClustering(...).fit(X).cluster_centers_``.
    tol
        stop when the largest membership change is below ``tol``.

    Attributes
    ----------
    cluster_centers_ (c, s), memberships_ (n, c), objective_ (J_m history, one per iteration,
    non-increasing), n_iter_.
    """

    def __init__(
        self,
        n_clusters: int = 2,
        *,
        m: float = 2.0,
        init: str | ArrayLike = "random",
        max_iter: int = 300,
        tol: float = 1e-6,
        seed: int = 0,
    ) -> None:
        self.n_clusters = n_clusters
        self.m = m
        self.init = init
        self.max_iter = max_iter
        self.tol = tol
        self.seed = seed

    def fit(self, X: ArrayLike, y: object = None) -> FuzzyCMeans:
        P = _as_points(X)
        m = float(self.m)
        if not (math.isfinite(m) and m > 1):
            raise InputError(f"fuzzifier m must be > 1, got {self.m}", field="m")
        if isinstance(self.init, str):
            if self.init != "random":
                raise InputError(f"init must be 'random' or an array of centres, got {self.init!r}", field="init")
            c = int(self.n_clusters)
            if not 1 <= c <= P.shape[0]:
                raise InputError(f"n_clusters must be in 1..{P.shape[0]}, got {c}", field="n_clusters")
            U = np.random.default_rng(self.seed).random((P.shape[0], c))
            U /= U.sum(axis=1, keepdims=True)
            V = self._centers(P, U, m)
        else:
            V = _as_points(self.init, "init")
            if V.shape[1] != P.shape[1]:
                raise InputError(f"init centres have {V.shape[1]} coordinates, points {P.shape[1]}", field="init")
            U = np.full((P.shape[0], V.shape[0]), np.inf)  # no memberships yet: never "converged" at once
        history = []
        for _ in range(int(self.max_iter)):
            U_new = fcm_memberships(P, V, m)
            V = self._centers(P, U_new, m)
            history.append(fcm_objective(P, V, U_new, m))
            with np.errstate(invalid="ignore"):
                change = float(np.abs(U_new - U).max())
            U = U_new
            if change < self.tol:
                break
        self.cluster_centers_ = V
        self.memberships_ = U
        self.objective_ = np.array(history)
        self.n_iter_ = len(history)
        self.n_features_in_ = P.shape[1]
        return self

    @staticmethod
    def _centers(P: FloatArray, U: FloatArray, m: float) -> FloatArray:
        Um = U**m
        den = Um.sum(axis=0)
        if (den <= 0).any():
            raise DegenerateError("a fuzzy cluster centre", "no point has membership in it")
        return (Um.T @ P) / den[:, None]

    def predict(self, X: ArrayLike) -> NDArray[np.int64]:
        return np.argmax(fcm_memberships(X, self.cluster_centers_, self.m), axis=1)
