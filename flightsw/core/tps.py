"""Thin-plate-spline robust point matching (TPS-RPM) with deterministic annealing.

Chui & Rangarajan, "A new point matching algorithm for non-rigid registration", CVIU 89,
2003: the paper's λ > 0 registration. The model (slots ``v_a``, ``(K, 2)``) is warped onto
the scene (drone positions ``x_i``, ``(N, 2)``) by a thin-plate spline

    f(v) = [1, v]·d + Σ_b w_b·φ(‖v − v_b‖),   φ(r) = r²·log r,   Pᵀw = 0,

``d`` ``(3, 2)`` affine, ``w`` ``(K, 2)`` warp, ``P = [1, V]`` ``(K, 3)``. The fit runs in
coordinates normalised by the model (centroid at 0, RMS radius 1), so λ is dimensionless and
means the same stiffness for any formation size; temperatures and energies are reported in
m². It starts from the translation that aligns the two centroids. Each iteration at
temperature ``T``:

1. soft correspondence ``M`` ``(N + 1, K + 1)``: ``m_ia ∝ exp(−‖x_i − f(v_a)‖² / (2T))``,
   with an outlier row and column of weight ``exp(−outlier_m² / (2T))`` (a match farther
   than ``outlier_m`` is less likely than "unmatched"); Sinkhorn normalisation (scaling
   vectors on the row-stabilised exponentials) makes the N drone rows and the K slot
   columns sum to one, the outlier row and column absorbing the rest (N ≠ K is allowed).
2. TPS fit to the virtual targets ``y_a = Σ_i m_ia·x_i / s_a``, ``s_a = Σ_i m_ia``, each
   weighted by ``s_a``: minimise ``Σ_a s_a‖y_a − f(v_a)‖² + λ_T·tr(wᵀΦw)``, solved exactly by
   ``[[Φ + λ_T·S⁻¹, P], [Pᵀ, 0]]·[w; d] = [Y; 0]``.
3. log ``T``, the soft E_TPS ``Σ_ia m_ia‖x_i − f(v_a)‖² + λ_T·tr(wᵀΦw)`` and the bending
   energy ``tr(wᵀΦw)`` (dimensionless).
4. ``T ← rate·T``; the regulariser follows, ``λ_T = λ·T / T_final`` (Chui's schedule: stiff,
   nearly affine at high temperature, ``λ`` at the end).

The final hard assignment is :func:`flightsw.core.assignment.assign_cost_matrix` on the
residuals ``‖x_i − f(v_a)‖²`` (so the apex-first rule holds here too), and the final
E_TPS is the paper's ``Σ_i ‖x_i − f(v_π(i))‖² + λ·tr(wᵀΦw)`` for that assignment.

Deterministic: no random numbers; ``min(max_iterations, ⌊log(T_final/T_init)/log rate⌋ + 1)``
iterations. Limitation: the affine part is not regularised (as in Chui's basic form), so a
large rotation of a V (an affinely symmetric shape) can be matched with its wings swapped.

Degenerate models. A TPS needs three non-collinear model points. With fewer than three slots
in use, collinear slots (line and column formations) or ``λ = 0`` (the paper: "the closest
points are mapped", E_TPS = Σ‖x_i − v_π(i)‖², f the identity), :func:`tps_rpm` returns the
optimal assignment of :func:`~flightsw.core.assignment.assign_slots` with ``fallback`` set.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from flightsw.core.assignment import (
    SubsetRule,
    assign_cost_matrix,
    assign_slots,
    squared_distances_m2,
)


@dataclass(frozen=True)
class TpsRpmParams:
    """Annealing schedule. Temperatures are in m²; ``None`` ones are derived from the point
    sets: ``t_init_m2`` = mean squared scene-to-model distance after centring (≈ the
    formation's size²), ``t_final_m2`` = (nearest-slot spacing / 10)². ``lam`` is the
    paper's λ, dimensionless: the spline is fitted in coordinates normalised by the model's
    RMS radius, so one λ means the same stiffness for a formation of any size or spacing."""

    lam: float = 1.0
    t_init_m2: float | None = None
    t_final_m2: float | None = None
    rate: float = 0.9
    max_iterations: int = 100
    sinkhorn_iterations: int = 30
    sinkhorn_tol: float = 1e-4
    outlier_m: float | None = None  # default: 3 x the nearest-slot spacing
    subset: SubsetRule = "front"


@dataclass(frozen=True)
class TpsWarp:
    """The spline in metres: ``f(p) = c + s·f̃((p − c) / s)`` with ``c`` = ``centre_m``,
    ``s`` = ``scale_m`` and ``f̃(u) = [1, u]·affine + Σ_b warp[b]·φ(‖u − control[b]‖)`` on
    normalised coordinates (``control`` ``(K, 2)``, ``affine`` ``(3, 2)``, ``warp``
    ``(K, 2)``)."""

    centre_m: np.ndarray  # (2,)
    scale_m: float
    control: np.ndarray
    affine: np.ndarray
    warp: np.ndarray

    def __call__(self, points_m: np.ndarray) -> np.ndarray:
        """``f`` at ``(p, 2)`` points in metres, returns ``(p, 2)`` metres."""
        u = (np.asarray(points_m, dtype=float) - self.centre_m) / self.scale_m
        k = _kernel(np.sqrt(squared_distances_m2(u, self.control)))
        fu = np.column_stack([np.ones(len(u)), u]) @ self.affine + k @ self.warp
        mapped_m: np.ndarray = self.centre_m + self.scale_m * fu
        return mapped_m

    def bending_energy(self) -> float:
        """``tr(wᵀΦw)`` (dimensionless), the TPS bending energy up to the integral's
        constant factor."""
        phi = _kernel(np.sqrt(squared_distances_m2(self.control, self.control)))
        return float(np.einsum("ak,ab,bk->", self.warp, phi, self.warp))


@dataclass(frozen=True)
class RegistrationResult:
    """Outcome of a registration of ``n`` drones onto ``m`` slots.

    ``slot_of_drone`` ``(n,)``; ``warped_slots_ne_m`` ``(m, 2)`` the model under ``f``
    (the slots themselves for the fallback); ``cost_m2`` the motion cost ``Σ_i ‖x_i −
    v_π(i)‖²`` to the *unwarped* slots (where the drones fly); ``e_tps_m2`` the final E_TPS;
    per-iteration logs (empty for the fallback); ``fallback`` names why TPS was not used.
    """

    slot_of_drone: np.ndarray
    warped_slots_ne_m: np.ndarray
    cost_m2: float
    e_tps_m2: float
    bending_energy: float
    temperatures_m2: list[float] = field(default_factory=list)
    e_tps_log_m2: list[float] = field(default_factory=list)
    bending_log: list[float] = field(default_factory=list)
    fallback: str | None = None

    @property
    def iterations(self) -> int:
        return len(self.temperatures_m2)


def _kernel(r: np.ndarray) -> np.ndarray:
    """φ(r) = r² log r, φ(0) = 0."""
    with np.errstate(divide="ignore", invalid="ignore"):
        out = r * r * np.log(r)
    return np.where(r > 0.0, out, 0.0)


def _collinear(points: np.ndarray) -> bool:
    centred = points - points.mean(axis=0)
    sv = np.linalg.svd(centred, compute_uv=False)
    return len(sv) < 2 or sv[1] <= 1e-9 * max(sv[0], 1.0)


def _nearest_spacing_m(points: np.ndarray) -> float:
    d = np.sqrt(squared_distances_m2(points, points))
    np.fill_diagonal(d, np.inf)
    return float(d.min())


def _sinkhorn(log_m: np.ndarray, iterations: int, tol: float) -> np.ndarray:
    """Normalise ``exp(log_m)`` ``(N + 1, K + 1)``: rows ``:N`` and columns ``:K`` sum to one.
    The corner (outlier to outlier) is excluded. Scaling-vector form, ``M = diag(a)·E·diag(b)``.
    Each row of ``E`` is scaled by its maximum before exponentiation, so every row keeps an
    entry of 1 and the outlier row (constant) keeps every column alive; entries that
    underflow are matches ``exp(−700)`` times less likely than the row's best.
    """
    e = np.exp(log_m - log_m.max(axis=1, keepdims=True))
    e[-1, -1] = 0.0
    a = np.ones(e.shape[0])
    b = np.ones(e.shape[1])
    for _ in range(iterations):
        eb = e @ b
        if np.abs(a[:-1] * eb[:-1] - 1.0).max(initial=0.0) < tol:
            break
        a[:-1] = 1.0 / eb[:-1]
        b[:-1] = 1.0 / (a @ e)[:-1]
    match: np.ndarray = a[:, None] * e * b[None, :]
    return match


def _fit_tps(
    p: np.ndarray, phi: np.ndarray, targets: np.ndarray, weights: np.ndarray, lam: float
) -> tuple[np.ndarray, np.ndarray]:
    """Weighted TPS fit, returns ``(affine (3, 2), warp (K, 2))``."""
    k = len(p)
    a = np.zeros((k + 3, k + 3))
    a[:k, :k] = phi + np.diag(lam / np.maximum(weights, 1e-9))
    a[:k, k:] = p
    a[k:, :k] = p.T
    rhs = np.zeros((k + 3, 2))
    rhs[:k] = targets
    sol = np.linalg.solve(a, rhs)
    return sol[k:], sol[:k]


def _fallback(
    positions: np.ndarray, slots: np.ndarray, subset: SubsetRule, why: str
) -> RegistrationResult:
    slot_of, cost = assign_slots(positions, slots, subset)
    return RegistrationResult(
        slot_of_drone=slot_of,
        warped_slots_ne_m=slots.copy(),
        cost_m2=cost,
        e_tps_m2=cost,
        bending_energy=0.0,
        fallback=why,
    )


def tps_rpm(
    positions_ne_m: np.ndarray, slots_ne_m: np.ndarray, params: TpsRpmParams | None = None
) -> RegistrationResult:
    """Register drones ``(n, 2)`` onto slots ``(m, 2)`` (one frame, m >= n) by TPS-RPM.

    With ``params.subset == "front"`` and ``n < m`` only the first ``n`` slots are the model
    (pass them re-centred, see :func:`~flightsw.core.assignment.active_slots_fr_m`); with
    ``"best"`` all ``m`` slots are the model and the outlier row takes the spare ones.
    """
    params = params if params is not None else TpsRpmParams()
    x_m = np.asarray(positions_ne_m, dtype=float)
    slots = np.asarray(slots_ne_m, dtype=float)
    n, m = len(x_m), len(slots)
    if m < n:
        raise ValueError(f"{n} drones but only {m} slots")
    k = n if params.subset == "front" else m
    if params.lam <= 0.0:
        return _fallback(x_m, slots, params.subset, "lambda = 0: optimal assignment")
    if k < 3 or n < 3:
        return _fallback(x_m, slots, params.subset, "fewer than 3 points: optimal assignment")
    if _collinear(slots[:k]):
        return _fallback(x_m, slots, params.subset, "collinear slots: optimal assignment")

    # Normalised coordinates: model centroid at 0, model RMS radius 1.
    centre = slots[:k].mean(axis=0)
    scale = float(np.sqrt(((slots[:k] - centre) ** 2).sum(axis=1).mean()))
    v = (slots[:k] - centre) / scale
    x = (x_m - centre) / scale
    spacing = _nearest_spacing_m(v)
    offset = x.mean(axis=0) - v.mean(axis=0)  # centroid-based start: f = translation
    t_init = params.t_init_m2 / scale**2 if params.t_init_m2 is not None else None
    if t_init is None:
        t_init = float(squared_distances_m2(x - offset, v).mean())
    t_final = (
        params.t_final_m2 / scale**2 if params.t_final_m2 is not None else (spacing / 10.0) ** 2
    )
    t_init = max(t_init, t_final)
    out_m = params.outlier_m / scale if params.outlier_m is not None else 3.0 * spacing
    outlier2 = out_m**2

    p = np.column_stack([np.ones(k), v])
    phi = _kernel(np.sqrt(squared_distances_m2(v, v)))
    affine = np.vstack([offset, np.eye(2)])
    warp = np.zeros((k, 2))
    temps: list[float] = []
    e_log: list[float] = []
    bend_log: list[float] = []
    t = t_init
    iterations = max(1, min(params.max_iterations, _steps(t_init, t_final, params.rate)))
    for _ in range(iterations):
        fv = p @ affine + phi @ warp
        log_m = np.full((n + 1, k + 1), -outlier2 / (2.0 * t))
        log_m[:n, :k] = -squared_distances_m2(x, fv) / (2.0 * t)
        mm = _sinkhorn(log_m, params.sinkhorn_iterations, params.sinkhorn_tol)
        inl = mm[:n, :k]
        s = inl.sum(axis=0)
        targets = (inl.T @ x) / np.maximum(s, 1e-12)[:, None]
        # A slot with (almost) no mass keeps its current image.
        targets = np.where(s[:, None] > 1e-12, targets, fv)
        lam_t = params.lam * t / t_final
        affine, warp = _fit_tps(p, phi, targets, s, lam_t)
        bend = float(np.einsum("ak,ab,bk->", warp, phi, warp))
        d2 = squared_distances_m2(x, p @ affine + phi @ warp)
        temps.append(t * scale**2)
        e_log.append((float((inl * d2).sum()) + lam_t * bend) * scale**2)
        bend_log.append(bend)
        t *= params.rate

    f = TpsWarp(centre_m=centre, scale_m=scale, control=v, affine=affine, warp=warp)
    warped_model = f(slots[:k])
    residual = squared_distances_m2(x_m, warped_model)
    slot_of = assign_cost_matrix(residual, params.subset)
    bend = bend_log[-1]
    e_tps = float(residual[np.arange(n), slot_of].sum()) + params.lam * bend * scale**2
    cost = float(squared_distances_m2(x_m, slots)[np.arange(n), slot_of].sum())
    warped_all = f(slots) if k < m else warped_model
    return RegistrationResult(
        slot_of_drone=slot_of,
        warped_slots_ne_m=warped_all,
        cost_m2=cost,
        e_tps_m2=e_tps,
        bending_energy=bend,
        temperatures_m2=temps,
        e_tps_log_m2=e_log,
        bending_log=bend_log,
    )


def _steps(t_init: float, t_final: float, rate: float) -> int:
    """Iterations to anneal from ``t_init`` down to ``t_final`` at ``rate`` (inclusive)."""
    if not 0.0 < rate < 1.0:
        raise ValueError(f"annealing rate must be in (0, 1), got {rate}")
    return math.floor(math.log(t_final / t_init) / math.log(rate)) + 1
