"""Obstacle tracker: one shared obstacle picture from every vehicle's detections.

Each obstacle is a constant-velocity Kalman filter (filterpy's ``predict`` / ``update``) on
the state ``x = [north_m, east_m, v_north_m_s, v_east_m_s]`` in the swarm frame.

Measurement model — a *converted measurement* filter: each (range, bearing) return is turned
into a Cartesian position ``z = observer + r (cos b, sin b)`` with the covariance
``R = J diag(σ_r², σ_b²) Jᵀ`` (J the Jacobian of that conversion at the measurement). We chose
it over an EKF on range/bearing because detections come from many observers at different
places: in Cartesian form they all update one linear filter with no per-observer
linearisation, and at the sensor's ranges (r σ_b ≈ 0.25 m at 25 m) the conversion bias is
negligible against σ_r.

Around the filter:
- gating: a detection may update a track only if its squared Mahalanobis distance to the
  track's prediction is under the chi-square gate (2 dof);
- association: the detections of one scan (one observer, one time) and the tracks are
  matched by the most likely assignment (scipy) under the gate (cost ``d² + ln det S``); a
  detection that fits no track starts a tentative one. A return is placed from where its
  observer believes it is, so the observer's own position error adds to its covariance;
- confirmation: M hits from one observer within a window; a tentative track that does not
  make it is dropped;
  a confirmed track is dropped once it has been in some sensor's view for ``stale_s``
  without a return (or, when the sensors' views are not given, ``stale_s`` without a
  return), and in any case ``lost_s`` after its last return: with forward-looking sensors an
  obstacle beside or behind the swarm gets no returns yet is still there, and forgetting it
  there let a vehicle re-forming beside it fly into it;
- radius: from the edge bearings, ``R = D sin((θ_right − θ_left) / 2)``, averaged over hits;
- out-of-order input: detections are held for ``reorder_lag_s`` and processed in time order;
  one that arrives later than that (older than what was already processed) is dropped and
  counted. The picture therefore lags real time by ``reorder_lag_s``, and every consumer
  predicts the tracks forward to its own time.

Beside the filter, each track keeps the paper's own estimate (equations 1–3) per observer,
so the filter's gain over it is measured (:mod:`flightsw.core.paper_estimate`).

Pure: time comes in with each call, nothing is modified in place.
"""

from __future__ import annotations

import math
from collections.abc import Iterable, Mapping
from dataclasses import dataclass
from functools import cache
from typing import Any

import msgspec
import numpy as np
from filterpy.kalman import predict as kf_predict
from filterpy.kalman import update as kf_update
from msgspec.structs import replace
from scipy.optimize import linear_sum_assignment
from scipy.stats import chi2

from flightsw.core.messages import DetectionMsg
from flightsw.core.paper_estimate import PaperEstimate, paper_estimate

H = np.array([[1.0, 0.0, 0.0, 0.0], [0.0, 1.0, 0.0, 0.0]])


@dataclass(frozen=True)
class TrackerParams:
    range_sigma_m: float = 0.2
    bearing_sigma_rad: float = 0.01
    observer_sigma_m: float = 0.0
    """How far off an observer's belief of its own position may be (1 sigma per axis). A
    return is placed from where its observer believes it is, so this error adds to the
    return's: without it, a track many observers have refined rejects the returns of the
    one whose estimate has drifted, and they seed a second track beside the first."""
    accel_sigma_m_s2: float = 0.3
    """Process noise: white acceleration of the obstacle (a CV target that may turn gently)."""
    initial_speed_sigma_m_s: float = 3.0
    """Prior on an unseen obstacle's speed (the fastest obstacle we plan for)."""
    gate_probability: float = 0.9999
    """Of a true return falling inside its track's gate. Many observers update one track
    tens of times a second, so a looser gate lets chance outliers seed duplicate tracks."""
    confirm_hits: int = 5
    confirm_window_s: float = 1.0
    """M of the M-of-N rule and the time N scans take: with 0.5 false returns per scan,
    3 hits in 0.6 s still let clutter through; 5 in 1 s did not in our benchmark. The M
    hits must come from one observer: a tentative track's gate is metres wide (its speed
    is unknown), and eight observers' false returns together fill it five times a second
    often enough to confirm phantoms in a long flight; one observer's rarely do."""
    stale_s: float = 2.0
    """Time in some sensor's view without a return after which a confirmed track is gone."""
    lost_s: float = 10.0
    """The longest a confirmed track is kept with no return while no sensor looks at it:
    predicted at constant velocity, its position uncertainty has grown to metres by then."""
    view_range_m: float = math.inf
    view_half_fov_rad: float = math.pi
    view_heading_rad: float = 0.0
    """The observers' sensor footprint (range, half field of view, heading of its centre line
    in the swarm frame): where a track's obstacle would give returns if it were there."""
    coasting_s: float = 0.3
    """A track this long without a return is coasting (three scans of a 10 Hz sensor: one
    dropout does not make it so); of two tracks of one obstacle, a coasting one goes."""
    reorder_lag_s: float = 0.25
    max_tracks: int = 64
    paper_window_s: float = 1.0
    """Window of the paper's equation (3) beside the filter (``SensorConfig.paper_window_s``)."""

    @property
    def gate_chi2(self) -> float:
        """Gate on a position measurement (2 degrees of freedom)."""
        return _chi2_gate(self.gate_probability, 2)

    @property
    def state_gate_chi2(self) -> float:
        """Gate on a difference of two full states (4 degrees of freedom)."""
        return _chi2_gate(self.gate_probability, 4)


@cache
def _chi2_gate(p: float, dof: int) -> float:
    return float(chi2.ppf(p, df=dof))


class Track(msgspec.Struct, frozen=True):
    """One obstacle's filter. ``x`` ``(4,)`` [n, e, vn, ve], ``P`` ``(4, 4)`` at ``t_s``.
    (A struct: every vehicle predicts each track every step.)"""

    track_id: int
    x: np.ndarray
    P: np.ndarray
    t_s: float
    first_s: float
    last_hit_s: float
    hits: int
    confirmed: bool
    radius_sum_m: float
    radius_n: int
    paper: Mapping[int, PaperEstimate] = msgspec.field(default_factory=dict)
    """The paper's estimate, per observing vehicle id (latest)."""
    observer_hits: Mapping[int, int] = msgspec.field(default_factory=dict)
    """Returns given to the track, per observing vehicle id."""
    missed_s: float = 0.0
    """Time since the last return during which the track was in some sensor's view."""
    checked_s: float = -math.inf
    """Up to when ``missed_s`` is counted (the tracker's processed time)."""
    band_sum_m: tuple[float, float] = (0.0, 0.0)
    """Sums of the bottoms and tops of the returns that measured the obstacle's altitudes."""
    band_n: int = 0

    @property
    def radius_m(self) -> float:
        return self.radius_sum_m / max(1, self.radius_n)

    @property
    def altitude_band_m(self) -> tuple[float, float] | None:
        """The altitudes the obstacle spans, averaged over the returns that measured them;
        None when none did (it is taken to span every altitude)."""
        if self.band_n == 0:
            return None
        return (self.band_sum_m[0] / self.band_n, self.band_sum_m[1] / self.band_n)

    @property
    def pos_ne_m(self) -> np.ndarray:
        return self.x[:2]

    @property
    def vel_ne_m_s(self) -> np.ndarray:
        return self.x[2:]


class TrackerState(msgspec.Struct, frozen=True):
    tracks: tuple[Track, ...] = ()
    pending: tuple[DetectionMsg, ...] = ()
    """Detections held back for re-ordering, sorted by time."""
    processed_until_s: float = -math.inf
    next_id: int = 1
    late_dropped: int = 0
    gated_out: int = 0


def transition(dt_s: float) -> np.ndarray:
    F = np.eye(4)
    F[0, 2] = F[1, 3] = dt_s
    return F


def process_noise(dt_s: float, accel_sigma_m_s2: float) -> np.ndarray:
    """Piecewise white-noise acceleration, per axis ``σ² [[dt⁴/4, dt³/2], [dt³/2, dt²]]``.

    The matrix filterpy's ``Q_discrete_white_noise(dim=2, block_size=2,
    order_by_dim=False)`` builds (a unit test holds them equal), written out because it is
    built for every prediction and the general routine costs more than the filter step.
    """
    var = accel_sigma_m_s2 * accel_sigma_m_s2
    a, b, c = var * dt_s**4 / 4.0, var * dt_s**3 / 2.0, var * dt_s * dt_s
    return np.array([[a, 0.0, b, 0.0], [0.0, a, 0.0, b], [b, 0.0, c, 0.0], [0.0, b, 0.0, c]])


def max_std_m(P2: np.ndarray) -> float:
    """Square root of the largest eigenvalue of a 2x2 covariance (closed form)."""
    a, b, d = float(P2[0, 0]), float(P2[0, 1]), float(P2[1, 1])
    return math.sqrt(max(0.0, 0.5 * (a + d) + math.hypot(0.5 * (a - d), b)))


def predicted_position_std_m(P: np.ndarray, dt_s: float | np.ndarray, cap_s: float) -> np.ndarray:
    """Largest standard deviation of the position predicted ``dt_s`` ahead (each capped at
    ``cap_s``) at constant velocity from a state covariance ``P`` ``(4, 4)``, without process
    noise: the position block of F P Fᵀ, P_pp + τ (P_pv + P_vp) + τ² P_vv, its largest
    eigenvalue in closed form. ``dt_s`` of any shape; the result has its shape."""
    P = np.asarray(P, dtype=float)
    tau = np.minimum(np.asarray(dt_s, dtype=float), cap_s)[..., None, None]
    pos = P[:2, :2] + tau * (P[:2, 2:] + P[2:, :2]) + tau**2 * P[2:, 2:]
    a, b, d = pos[..., 0, 0], pos[..., 0, 1], pos[..., 1, 1]
    std_m: np.ndarray = np.sqrt(np.maximum(0.0, 0.5 * (a + d) + np.hypot(0.5 * (a - d), b)))
    return std_m


def predict_track(track: Track, t_s: float, params: TrackerParams) -> Track:
    """The track's state predicted to ``t_s`` (no-op when ``t_s`` is not later)."""
    dt = t_s - track.t_s
    if dt <= 0.0:
        return track
    x, P = kf_predict(track.x, track.P, transition(dt), process_noise(dt, params.accel_sigma_m_s2))
    return Track(
        track.track_id, x, 0.5 * (P + P.T), t_s, track.first_s, track.last_hit_s, track.hits,
        track.confirmed, track.radius_sum_m, track.radius_n, track.paper, track.observer_hits,
        track.missed_s, track.checked_s, track.band_sum_m, track.band_n,
    )  # fmt: skip


def measurements(dets: list[DetectionMsg], params: TrackerParams) -> tuple[np.ndarray, np.ndarray]:
    """Converted Cartesian positions ``(m, 2)`` of detections and their covariances
    ``(m, 2, 2)``: ``R = J diag(σ_r², σ_b²) Jᵀ + σ_o² I`` with J the Jacobian of the conversion
    and σ_o the observer's own position error."""
    r = np.array([d.range_m for d in dets])
    b = np.array([d.bearing_rad for d in dets])
    obs = np.array([d.observer_ne_m for d in dets])
    c, s = np.cos(b), np.sin(b)
    z = obs + np.stack([r * c, r * s], axis=1)
    vr, vb = params.range_sigma_m**2, params.bearing_sigma_rad**2
    rr = (r * r) * vb
    R = np.empty((len(dets), 2, 2))
    R[:, 0, 0] = c * c * vr + s * s * rr
    R[:, 1, 1] = s * s * vr + c * c * rr
    R[:, 0, 1] = R[:, 1, 0] = c * s * (vr - rr)
    R[:, 0, 0] += params.observer_sigma_m**2
    R[:, 1, 1] += params.observer_sigma_m**2
    return z, R


def measurement(det: DetectionMsg, params: TrackerParams) -> tuple[np.ndarray, np.ndarray]:
    """One detection's converted position ``(2,)`` and covariance ``(2, 2)``."""
    z, R = measurements([det], params)
    return z[0], R[0]


def _inv2(S: np.ndarray) -> np.ndarray:
    """Inverses of a stack of 2x2 symmetric matrices ``(..., 2, 2)``."""
    det = S[..., 0, 0] * S[..., 1, 1] - S[..., 0, 1] * S[..., 1, 0]
    inv = np.empty_like(S)
    inv[..., 0, 0] = S[..., 1, 1] / det
    inv[..., 1, 1] = S[..., 0, 0] / det
    inv[..., 0, 1] = -S[..., 0, 1] / det
    inv[..., 1, 0] = -S[..., 1, 0] / det
    return inv


def radius_from_edges_m(det: DetectionMsg) -> float:
    """Obstacle radius from the angle its edges subtend: ``D sin(half-angle)``."""
    half = 0.5 * math.remainder(det.right_edge_rad - det.left_edge_rad, 2.0 * math.pi)
    return det.range_m * math.sin(min(abs(half), 0.5 * math.pi))


def mahalanobis_costs(
    tracks: list[Track], z: np.ndarray, R: np.ndarray
) -> tuple[np.ndarray, np.ndarray]:
    """Squared Mahalanobis distances ``(m, T)`` of measurements ``z`` ``(m, 2)`` (covariances
    ``R`` ``(m, 2, 2)``) to each track's predicted position, and ``ln det S`` of each pair's
    innovation covariance ``(m, T)``."""
    cost = np.empty((len(z), len(tracks)))
    logdet = np.empty((len(z), len(tracks)))
    for j, tr in enumerate(tracks):
        y = z - tr.x[:2]
        S = tr.P[:2, :2][None] + R
        cost[:, j] = np.einsum("mi,mij,mj->m", y, _inv2(S), y)
        logdet[:, j] = np.log(S[:, 0, 0] * S[:, 1, 1] - S[:, 0, 1] * S[:, 1, 0])
    return cost, logdet


def _new_track(det: DetectionMsg, track_id: int, params: TrackerParams) -> Track:
    z, R = measurement(det, params)
    P = np.zeros((4, 4))
    P[:2, :2] = R
    P[2, 2] = P[3, 3] = params.initial_speed_sigma_m_s**2
    return Track(
        track_id=track_id,
        x=np.array([z[0], z[1], 0.0, 0.0]),
        P=P,
        t_s=det.t_s,
        first_s=det.t_s,
        last_hit_s=det.t_s,
        hits=1,
        confirmed=params.confirm_hits <= 1,
        radius_sum_m=radius_from_edges_m(det),
        radius_n=1,
        paper={det.sender_id: paper_estimate(None, det)},
        observer_hits={det.sender_id: 1},
        **_with_bands((0.0, 0.0), 0, [det]),
    )


def _with_bands(
    band_sum_m: tuple[float, float], band_n: int, dets: list[DetectionMsg]
) -> dict[str, Any]:
    """A track's altitude-band sums with ``dets``' measured bands added."""
    bottom, top = band_sum_m
    for det in dets:
        if det.altitude_band_m is not None:
            bottom += det.altitude_band_m[0]
            top += det.altitude_band_m[1]
            band_n += 1
    return {"band_sum_m": (bottom, top), "band_n": band_n}


def _update(
    track: Track,
    dets: list[DetectionMsg],
    z_all: np.ndarray,
    R_all: np.ndarray,
    params: TrackerParams,
) -> Track:
    """Update a track with every return given to it at one time (one per observer).

    Returns of the same instant with independent noise are fused in information form into
    one measurement, ``R = (Σ R_i⁻¹)⁻¹``, ``z = R Σ R_i⁻¹ z_i``: for a linear filter this equals
    updating with each in turn, at a fraction of the cost.
    """
    if len(dets) == 1:
        z, R = z_all[0], R_all[0]
    else:
        infos = _inv2(R_all)
        R = _inv2(infos.sum(axis=0))
        z = R @ np.einsum("mij,mj->i", infos, z_all)
        R = 0.5 * (R + R.T)
    x, P = kf_update(track.x, track.P, z, R, H)
    t = dets[0].t_s
    paper, observer_hits = dict(track.paper), dict(track.observer_hits)
    for det in dets:
        previous = track.paper.get(det.sender_id)
        paper[det.sender_id] = paper_estimate(previous, det, params.paper_window_s)
        observer_hits[det.sender_id] = observer_hits.get(det.sender_id, 0) + 1
    confirmed = track.confirmed or (
        max(observer_hits.values()) >= params.confirm_hits
        and t - track.first_s <= params.confirm_window_s
    )
    return Track(
        track_id=track.track_id,
        x=x,
        P=0.5 * (P + P.T),
        t_s=t,
        first_s=track.first_s,
        last_hit_s=t,
        hits=track.hits + len(dets),
        confirmed=confirmed,
        radius_sum_m=track.radius_sum_m + sum(radius_from_edges_m(d) for d in dets),
        radius_n=track.radius_n + len(dets),
        paper=paper,
        observer_hits=observer_hits,
        checked_s=t,
        **_with_bands(track.band_sum_m, track.band_n, dets),
    )


def _associate(cost: np.ndarray, logdet: np.ndarray, gate: float) -> dict[int, int]:
    """Most likely one-to-one assignment of one observer's returns (rows) to tracks
    (columns) under the gate: ``{row: column}``.

    Gated on the Mahalanobis distance ``d²``, ranked by the negative log likelihood
    ``d² + ln det S``: by ``d²`` alone a vague new track (a clutter return's, metres of
    uncertainty) outbids the sharp track of the obstacle the return came from, and grows
    into a phantom beside it."""
    if cost.shape[1] == 0:
        return {}
    if cost.shape[0] == 1:  # the common case: one return per observer and scan, in floats
        best, best_j = math.inf, -1
        for j, (d2, ln_det) in enumerate(zip(cost[0].tolist(), logdet[0].tolist())):  # noqa: B905
            if d2 <= gate:
                nll_j = d2 + ln_det
                if nll_j != nll_j or nll_j == -math.inf:  # a degenerate gate: trust none
                    return {}
                if nll_j < best:
                    best, best_j = nll_j, j
        return {0: best_j} if best_j >= 0 else {}
    nll = np.where(cost <= gate, cost + logdet, np.inf)
    rows, cols = linear_sum_assignment(np.where(np.isfinite(nll), nll, 1e9))
    pairs = zip(rows, cols, strict=True)
    return {int(r): int(c) for r, c in pairs if cost[r, c] <= gate}


def _scan(state: TrackerState, scan: list[DetectionMsg], params: TrackerParams) -> TrackerState:
    """Take in every return of one instant, from one or more observers."""
    t = scan[0].t_s
    tracks = [predict_track(tr, t, params) for tr in state.tracks]
    gate = params.gate_chi2
    z_all, R_all = measurements(scan, params)
    cost_all, logdet_all = mahalanobis_costs(tracks, z_all, R_all)
    # A track remembered out of view takes no returns: its gate has grown to metres and a
    # false return inside it would carry it off (seen: 4 m/s from one clutter return). The
    # obstacle seen again starts a track of its own, which then replaces it.
    remembered = np.array([_remembered(tr, t, params) for tr in tracks], dtype=bool)
    cost_all[:, remembered] = np.inf
    by_observer: dict[int, list[int]] = {}
    for i, det in enumerate(scan):
        by_observer.setdefault(det.sender_id, []).append(i)
    given: dict[int, list[int]] = {}
    next_id, gated_out = state.next_id, state.gated_out
    new_tracks: list[Track] = []
    for indices in by_observer.values():
        cost = cost_all[indices]
        assigned = _associate(cost, logdet_all[indices], gate)
        for k, i in enumerate(indices):
            if k in assigned:
                given.setdefault(assigned[k], []).append(i)
            elif bool((cost[k] <= gate).any()):
                # Inside a track's gate but not given to it: a second return near one
                # obstacle in one scan, not a new obstacle.
                gated_out += 1
            elif len(tracks) + len(new_tracks) < params.max_tracks:
                gated_out += bool(tracks)
                new_tracks.append(_new_track(scan[i], next_id, params))
                next_id += 1
    kept = list(state.tracks)
    now = list(tracks)  # every track at t, for the duplicate test
    for j, indices in given.items():
        dets = [scan[i] for i in indices]
        kept[j] = now[j] = _update(tracks[j], dets, z_all[indices], R_all[indices], params)
    return replace(
        state,
        tracks=_merge_duplicates(kept + new_tracks, now + new_tracks, params),
        next_id=next_id,
        gated_out=gated_out,
    )


def _merge_duplicates(
    tracks: list[Track], now: list[Track], params: TrackerParams
) -> tuple[Track, ...]:
    """Drop a track that is statistically the same obstacle as a stronger one.

    Several observers may each start a track on a new obstacle in the same instant, and a
    chance outlier may seed one beside a true track. Tracks are compared by the Mahalanobis
    distance of their predicted states (position and velocity, so two obstacles crossing
    each other stay two) under their summed covariances.

    Two confirmed tracks whose centres are closer than the larger one's radius are one
    obstacle too, whatever their velocities: solid obstacles at the swarm's altitude cannot
    overlap that far (two that pass each other are at least the sum of their radii apart).
    An observer whose own position is off by more than its returns' gate can feed such a
    ghost beside the true track, with a wrong velocity that carries it across the swarm's
    plans until it goes stale.

    A track remembered out of view (no return for ``stale_s``) is compared only with
    confirmed tracks, and loses to any of them: a tentative track inside its wide
    covariance may be clutter, a confirmed one is the obstacle seen again.

    Of a pair, a confirmed track beats a tentative one, one still getting returns beats one
    coasting (none for :attr:`TrackerParams.coasting_s`: the true track of an obstacle that
    turned out of its gate is the new one), then more hits, then the older. ``now`` holds
    the same tracks predicted to the instant of the scan.
    """
    if len(tracks) < 2:
        return tuple(tracks)
    # Every pair at once (k² small solves in one call: with clutter, tens of tentative
    # tracks are alive and the pairwise loop dominated the tracker's time).
    x = np.stack([tr.x for tr in now])  # (k, 4)
    P = np.stack([tr.P for tr in now])  # (k, 4, 4)
    y = x[:, None, :] - x[None, :, :]
    S = P[:, None, :, :] + P[None, :, :, :]
    d2 = np.einsum("ijd,ijd->ij", y, np.linalg.solve(S, y[..., None])[..., 0])
    radii_m = np.array([tr.radius_m for tr in now])
    confirmed = np.array([tr.confirmed for tr in now])
    coasting = [tr.t_s - tr.last_hit_s > params.coasting_s for tr in now]
    remembered = np.array([_remembered(tr, tr.t_s, params) for tr in now], dtype=bool)
    both = np.outer(confirmed, confirmed)
    overlap = np.linalg.norm(y[..., :2], axis=2) < np.maximum.outer(radii_m, radii_m)
    # A remembered track's covariance is metres wide: only a confirmed track replaces it.
    comparable = ~np.logical_or.outer(remembered, remembered) | both
    same = ((d2 <= params.state_gate_chi2) & comparable) | (overlap & both)
    order = sorted(
        range(len(tracks)),
        key=lambda i: (remembered[i], not confirmed[i], coasting[i], -now[i].hits, now[i].track_id),
    )
    kept: list[int] = []
    for i in order:
        if not any(same[i, k] for k in kept):
            kept.append(i)
    return tuple(tracks[i] for i in sorted(kept))


def ingest(
    state: TrackerState,
    detections: Iterable[DetectionMsg],
    t_s: float,
    params: TrackerParams,
    observers_ne_m: np.ndarray | None = None,
) -> TrackerState:
    """Take in new detections and process those older than ``t_s - reorder_lag_s``.
    ``observers_ne_m`` ``(k, 2)``: where the vehicles carrying sensors are now; a track
    that none of them could see does not go stale (``None``: every track can be seen)."""
    late = 0
    pending = list(state.pending)
    for det in detections:
        if det.t_s <= state.processed_until_s:
            late += 1
        else:
            pending.append(det)
    pending.sort(key=lambda d: (d.t_s, d.sender_id, d.seq))
    horizon = t_s - params.reorder_lag_s
    due = [d for d in pending if d.t_s <= horizon]
    rest = tuple(d for d in pending if d.t_s > horizon)
    state = replace(state, pending=rest, late_dropped=state.late_dropped + late)
    i = 0
    while i < len(due):
        j = i
        while j < len(due) and due[j].t_s == due[i].t_s:
            j += 1
        state = _scan(state, due[i:j], params)
        i = j
    if due:
        state = replace(state, processed_until_s=max(state.processed_until_s, due[-1].t_s))
    return _prune(state, t_s, params, observers_ne_m)


def in_view(pos_ne_m: np.ndarray, observers_ne_m: np.ndarray, params: TrackerParams) -> bool:
    """Is a point inside some observer's sensor footprint?"""
    rel = np.asarray(pos_ne_m, dtype=float) - np.asarray(observers_ne_m, dtype=float)
    dist = np.hypot(rel[:, 0], rel[:, 1])
    near = dist <= params.view_range_m
    if params.view_half_fov_rad < math.pi:
        off = np.abs(
            np.remainder(np.arctan2(rel[:, 1], rel[:, 0]) - params.view_heading_rad + math.pi,
                         2.0 * math.pi) - math.pi
        )  # fmt: skip
        near &= off <= params.view_half_fov_rad
    return bool(near.any())


def _prune(
    state: TrackerState, t_s: float, params: TrackerParams, observers_ne_m: np.ndarray | None
) -> TrackerState:
    """Drop tentative tracks past their confirmation window and confirmed ones gone stale
    (module docstring); count, per confirmed track, the time it was in view unrefreshed."""
    now = t_s - params.reorder_lag_s  # the time the picture is at
    keep = []
    for tr in state.tracks:
        if not tr.confirmed:
            if now - tr.first_s <= params.confirm_window_s:
                keep.append(tr)
            continue
        unseen = now - tr.last_hit_s
        if observers_ne_m is None:
            if unseen <= params.stale_s:
                keep.append(tr)
            continue
        missed = tr.missed_s
        if now > tr.checked_s and len(observers_ne_m):
            at = tr.x[:2] + tr.x[2:] * (now - tr.t_s)
            if in_view(at, observers_ne_m, params):
                missed += now - max(tr.checked_s, tr.last_hit_s)
            tr = replace(tr, missed_s=missed, checked_s=now)
        if missed <= params.stale_s and unseen <= params.lost_s:
            keep.append(tr)
    return replace(state, tracks=tuple(keep))


def _remembered(track: Track, t_s: float, params: TrackerParams) -> bool:
    """A confirmed track with no return for ``stale_s`` at ``t_s`` (processed time), kept
    because no sensor looks where it is."""
    return track.confirmed and t_s - track.last_hit_s > params.stale_s


def recently_seen(track: Track, t_s: float, params: TrackerParams) -> bool:
    """Has the track had a return within ``stale_s`` of the picture's time? One that has
    not is kept only while no sensor looks at it (:func:`ingest`): it still keeps vehicles
    away, but nothing is planned afresh around a prediction that old."""
    return not _remembered(track, t_s - params.reorder_lag_s, params)


def confirmed_tracks(state: TrackerState, t_s: float, params: TrackerParams) -> list[Track]:
    """Confirmed tracks predicted to ``t_s``."""
    return [predict_track(tr, t_s, params) for tr in state.tracks if tr.confirmed]
