"""Threat assessment: does a tracked obstacle's predicted motion meet the swarm's plan?

The swarm's planned motion is its formation slots moving with the reference (the desired
centroid) at the planned velocity; the obstacle's is its track, constant velocity. For each
slot the closest point of approach (CPA) within the horizon is found in closed form; the
slot that comes closest defines:

- ``time_to_impact_s``: time of that CPA from now;
- ``point_of_impact_ne_m``: the obstacle's predicted position then (the paper's point of
  impact);
- ``d_impact_m``: distance from the swarm's reference now to the point of impact;
- ``danger_radius_m``: the Danger Zone around the point of impact, obstacle radius plus the
  safety distance plus ``k_sigma`` standard deviations of the track's position error (so a
  poorly known obstacle gets a wider berth). The error is the track's present uncertainty
  carried forward by the motion model, ``F P Fᵀ``, without the process noise, over the time
  to impact but at most ``uncertainty_horizon_s``: the swarm keeps the obstacle in view, the
  track keeps improving, and a plan the live track shows unsafe is replaced, so the margin
  has to cover what the prediction can drift before a re-plan, not an open-loop prediction
  over the whole approach (which, for an obstacle the swarm slowly overtakes, grows to tens
  of metres and sends the swarm far out of its way). The filter's manoeuvre noise held over
  tens of seconds would likewise make every obstacle a threat; a manoeuvre shows up in the
  track itself and is assessed again the next step.

A threat is raised when a slot's CPA distance falls inside the danger radius, i.e. the danger
zone intersects the formation's swept area within the horizon, once the track's velocity is
known well enough to plan against (its standard deviation under ``settle_speed_sigma_m_s``).
A fresh track starts with the prior speed uncertainty of an unseen obstacle, which would
make its first danger zones tens of metres wide; it settles within about a second under the
swarm's returns. An impact closer than ``urgent_s`` is raised at once, settled or not.
"""

from __future__ import annotations

from dataclasses import dataclass

import msgspec
import numpy as np

from flightsw.core.tracking import (
    Track,
    TrackerParams,
    max_std_m,
    predict_track,
    predicted_position_std_m,
    transition,
)


@dataclass(frozen=True)
class ThreatParams:
    horizon_s: float = 60.0
    k_sigma: float = 2.0
    settle_speed_sigma_m_s: float = 0.3
    urgent_s: float = 3.0
    uncertainty_horizon_s: float = 8.0
    """The track's uncertainty is carried forward at most this long (s) for the Danger Zone."""


class Threat(msgspec.Struct, frozen=True):
    track_id: int
    raised: bool
    time_to_impact_s: float
    point_of_impact_ne_m: tuple[float, float]
    d_impact_m: float
    danger_radius_m: float
    miss_distance_m: float
    """Predicted closest distance between a slot and the obstacle's centre."""
    closest_slot: int
    obstacle_radius_m: float


def closest_approach(
    rel_pos_m: np.ndarray, rel_vel_m_s: np.ndarray, horizon_s: float
) -> tuple[np.ndarray, np.ndarray]:
    """CPA of points moving at a common relative velocity, within ``[0, horizon_s]``.

    ``rel_pos_m`` ``(k, 2)``: obstacle minus each point now; ``rel_vel_m_s`` ``(2,)``:
    obstacle velocity minus the points' velocity. Returns ``(t_cpa_s (k,), miss_m (k,))``.
    """
    rel_pos = np.atleast_2d(np.asarray(rel_pos_m, dtype=float))
    w = np.asarray(rel_vel_m_s, dtype=float)
    ww = float(w @ w)
    if ww < 1e-12:
        t = np.zeros(len(rel_pos))
    else:
        t = np.clip(-(rel_pos @ w) / ww, 0.0, horizon_s)
    miss = np.linalg.norm(rel_pos + t[:, None] * w, axis=1)
    return t, miss


def plannable(track_now: Track, time_to_impact_s: float, params: ThreatParams) -> bool:
    """Is the track's velocity known well enough to plan against (standard deviation under
    ``settle_speed_sigma_m_s``), or its impact too near (``urgent_s``) to wait for that?
    What a raised threat needs, and what makes a track count in a plan."""
    settled = max_std_m(track_now.P[2:, 2:]) <= params.settle_speed_sigma_m_s
    return bool(settled or time_to_impact_s <= params.urgent_s)


def at_altitude(track: Track, altitude_m: float | None, min_separation_m: float) -> bool:
    """Does the track's obstacle reach within ``min_separation_m`` of ``altitude_m``? Yes
    for one whose altitudes were not measured, or when no altitude is given."""
    band = track.altitude_band_m
    if band is None or altitude_m is None:
        return True
    return band[0] - min_separation_m < altitude_m < band[1] + min_separation_m


def assess(
    track: Track,
    *,
    t_s: float,
    reference_ne_m: np.ndarray,
    planned_vel_ne_m_s: np.ndarray,
    slot_offsets_ne_m: np.ndarray,
    min_separation_m: float,
    tracker: TrackerParams,
    params: ThreatParams,
    formation_alt_m: float | None = None,
) -> Threat:
    """Assess one track (estimated at or before ``t_s``) against the swarm's plan. An
    obstacle whose measured altitudes stay clear of ``formation_alt_m`` by more than the
    separation (it passes over or under the formation) is no threat, wherever it goes."""
    now = predict_track(track, t_s, tracker)
    slots_now = np.asarray(reference_ne_m) + np.asarray(slot_offsets_ne_m)
    t_cpa, miss = closest_approach(
        now.pos_ne_m - slots_now, now.vel_ne_m_s - np.asarray(planned_vel_ne_m_s), params.horizon_s
    )
    j = int(np.argmin(miss))
    tau = float(t_cpa[j])
    F = transition(tau)
    poi = (F @ now.x)[:2]
    sigma = float(predicted_position_std_m(now.P, tau, params.uncertainty_horizon_s))
    danger = track.radius_m + min_separation_m + params.k_sigma * sigma
    return Threat(
        track_id=track.track_id,
        raised=bool(
            miss[j] < danger
            and plannable(now, tau, params)
            and at_altitude(track, formation_alt_m, min_separation_m)
        ),
        time_to_impact_s=tau,
        point_of_impact_ne_m=(float(poi[0]), float(poi[1])),
        d_impact_m=float(np.linalg.norm(poi - np.asarray(reference_ne_m))),
        danger_radius_m=danger,
        miss_distance_m=float(miss[j]),
        closest_slot=j,
        obstacle_radius_m=track.radius_m,
    )
