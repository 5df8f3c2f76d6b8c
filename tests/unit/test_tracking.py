"""The obstacle tracker: invariants, recovery, gating, association."""

import math
from dataclasses import replace

import msgspec
import numpy as np
import pytest
from filterpy.common import Q_discrete_white_noise
from hypothesis import given, settings
from hypothesis import strategies as st

from flightsw.core.tracking import (
    TrackerParams,
    TrackerState,
    _associate,
    confirmed_tracks,
    ingest,
    process_noise,
    radius_from_edges_m,
)
from tests.unit.perception_helpers import detection

PARAMS = TrackerParams()
RATE = 10.0


def fly(obstacles, seconds, observers=((0.0, 0.0),), params=PARAMS, t0=0.0, state=None,
        noise=None):  # fmt: skip
    """Feed scans at RATE of constant-velocity obstacles [(pos0, vel)] to one tracker."""
    state = state or TrackerState()
    rng = np.random.default_rng(0)
    seq = 0
    for k in range(int(seconds * RATE)):
        t = t0 + k / RATE
        dets = []
        for o, observer in enumerate(observers):
            for pos0, vel in obstacles:
                pos = (pos0[0] + vel[0] * t, pos0[1] + vel[1] * t)
                seq += 1
                kw = {}
                if noise:
                    kw = {"range_offset_m": rng.normal(0, noise[0]),
                          "bearing_offset_rad": rng.normal(0, noise[1])}  # fmt: skip
                dets.append(detection(observer, pos, t, sender_id=o + 1, seq=seq, **kw))
        state = ingest(state, dets, t, params)
    t_end = t0 + (int(seconds * RATE) - 1) / RATE
    # Process what the re-ordering window still holds.
    return ingest(state, [], t_end + params.reorder_lag_s, params), t_end


def test_process_noise_is_filterpys():
    for dt in (0.01, 0.1, 1.3):
        ours = process_noise(dt, 0.7)
        theirs = Q_discrete_white_noise(2, dt, 0.49, block_size=2, order_by_dim=False)
        assert np.allclose(ours, theirs, rtol=1e-12, atol=0)


def test_noise_free_constant_velocity_obstacle_is_recovered():
    pos0, vel = (40.0, 10.0), (-1.5, 0.7)
    state, t = fly([(pos0, vel)], 60.0)
    (track,) = confirmed_tracks(state, t, PARAMS)
    truth = np.array([pos0[0] + vel[0] * t, pos0[1] + vel[1] * t, *vel])
    assert np.abs(track.x - truth).max() < 1e-6
    assert track.radius_m == pytest.approx(2.0, abs=1e-9)


@settings(max_examples=25)
@given(
    pos=st.tuples(st.floats(-30, 30), st.floats(5, 30)),
    vel=st.tuples(st.floats(-3, 3), st.floats(-3, 3)),
    observers=st.lists(st.tuples(st.floats(-20, 20), st.floats(-20, 0)), min_size=1, max_size=4),
)
def test_covariance_stays_symmetric_positive_definite(pos, vel, observers):
    state = TrackerState()
    rng = np.random.default_rng(1)
    for k in range(30):
        t = k / RATE
        obst = (pos[0] + vel[0] * t, pos[1] + vel[1] * t)
        dets = [
            detection(ob, obst, t, sender_id=i + 1, seq=k,
                      range_offset_m=rng.normal(0, 0.2), bearing_offset_rad=rng.normal(0, 0.01))
            for i, ob in enumerate(observers)
            if math.dist(ob, obst) > 2.5
        ]  # fmt: skip
        state = ingest(state, dets, t, PARAMS)
        for tr in state.tracks:
            assert np.array_equal(tr.P, tr.P.T)
            assert np.linalg.eigvalsh(tr.P).min() > 0.0


def test_confirmation_needs_m_hits_and_stale_tracks_go():
    state, t = fly([((30.0, 0.0), (0.0, 0.0))], 0.2)  # two scans
    assert not confirmed_tracks(state, t + 1.0, PARAMS)
    state, t = fly([((30.0, 0.0), (0.0, 0.0))], 0.5)
    assert len(confirmed_tracks(state, t + 1.0, PARAMS)) == 1
    later = ingest(state, [], t + PARAMS.reorder_lag_s + PARAMS.stale_s + 0.1, PARAMS)
    assert later.tracks == ()


def test_a_track_no_sensor_looks_at_is_kept_until_lost_s_one_in_view_goes_stale():
    """A forward sensor (90° wide, looking north) and an obstacle seen at 30 m north that
    then stops giving returns: while the observer looks away from where the track predicts
    it, the track is kept (beside a swarm, no return does not mean no obstacle) for up to
    ``lost_s``; once it is in view again without a return it goes ``stale_s`` later."""
    params = replace(PARAMS, view_range_m=25.0, view_half_fov_rad=math.radians(45.0))
    state, t = fly([((20.0, 0.0), (0.0, 0.0))], 0.5, params=params)
    assert len(confirmed_tracks(state, t, params)) == 1
    behind = np.array([[40.0, 0.0]])  # the observer flew past: the obstacle is behind it
    at = t + params.stale_s + 1.0
    for k in range(int((at - t) * RATE)):
        state = ingest(state, [], t + k / RATE, params, behind)
    assert len(state.tracks) == 1, "dropped while no sensor could see it"
    for k in range(int((params.lost_s - (at - t)) * RATE) + 10):
        state = ingest(state, [], at + k / RATE, params, behind)
    assert state.tracks == (), "kept past lost_s"

    state, t = fly([((20.0, 0.0), (0.0, 0.0))], 0.5, params=params)
    looking = np.array([[0.0, 0.0]])  # still looking at it, and it gives no return
    for k in range(int((params.stale_s + params.reorder_lag_s - 0.3) * RATE)):
        state = ingest(state, [], t + k / RATE, params, looking)
    assert len(state.tracks) == 1
    for k in range(5):
        state = ingest(state, [], t + params.stale_s + params.reorder_lag_s + k / RATE,
                       params, looking)  # fmt: skip
    assert state.tracks == ()


def test_a_remembered_track_takes_no_returns_and_the_obstacle_seen_again_replaces_it():
    """Remembered out of view for 5 s, a track's gate is metres wide: a return 4 m off its
    prediction must not pull it there (a clutter return once carried one off at 4 m/s).
    It starts a track of its own, which once confirmed replaces the remembered one."""
    params = replace(PARAMS, view_range_m=25.0, view_half_fov_rad=math.radians(45.0))
    state, t = fly([((20.0, 0.0), (0.0, 0.0))], 0.5, params=params)
    (old,) = state.tracks
    behind = np.array([[40.0, 0.0]])
    for k in range(50):
        state = ingest(state, [], t + k / RATE, params, behind)
    t = t + 5.0
    looking = np.array([[0.0, 0.0]])
    seen_again = [detection((0.0, 0.0), (20.0, 4.0), t + k / RATE, seq=900 + k) for k in range(8)]
    state = ingest(state, seen_again[:1], t, params, looking)
    state = ingest(state, [], t + 0.5, params, looking)
    remembered = [tr for tr in state.tracks if tr.track_id == old.track_id]
    assert remembered and np.allclose(remembered[0].x, old.x), "the return moved it"
    assert len(state.tracks) == 2  # and it seeded a tentative track
    for k, det in enumerate(seen_again[1:], start=1):
        state = ingest(state, [det], t + k / RATE, params, looking)
    state = ingest(state, [], t + 1.5, params, looking)
    (now,) = confirmed_tracks(state, t + 1.5, params)
    assert now.track_id != old.track_id
    assert now.pos_ne_m == pytest.approx([20.0, 4.0], abs=0.3)


def test_a_single_return_is_not_a_track():
    state = ingest(TrackerState(), [detection((0, 0), (20, 0), 0.0)], 1.0, PARAMS)
    state = ingest(state, [], 3.0, PARAMS)
    assert state.tracks == ()


def test_gating_rejects_a_far_outlier():
    state, t = fly([((30.0, 0.0), (-1.0, 0.0))], 3.0)
    (before,) = confirmed_tracks(state, t, PARAMS)
    outlier = detection((0.0, 0.0), (before.x[0] + 15.0, before.x[1] + 5.0), t + 0.1, seq=999)
    after = ingest(state, [outlier], t + 0.1 + PARAMS.reorder_lag_s, PARAMS)
    kept = [tr for tr in after.tracks if tr.track_id == before.track_id]
    assert kept and kept[0].hits == before.hits, "the outlier did not update the track"
    assert any(not tr.confirmed for tr in after.tracks), "it seeded a tentative track"


def test_late_detections_are_dropped_and_counted():
    state, t = fly([((30.0, 0.0), (0.0, 0.0))], 1.0)
    old = detection((0.0, 0.0), (30.0, 0.0), t - 0.5, seq=500)
    after = ingest(state, [old], t + 0.1, PARAMS)
    assert after.late_dropped == 1


def test_out_of_order_within_the_lag_is_reordered():
    d1 = detection((0, 0), (30.0, 0.0), 0.0, seq=1)
    d2 = detection((0, 0), (29.9, 0.0), 0.1, seq=2)
    d3 = detection((0, 0), (29.8, 0.0), 0.2, seq=3)
    a = ingest(ingest(TrackerState(), [d2, d1], 0.15, PARAMS), [d3], 1.0, PARAMS)
    b = ingest(ingest(TrackerState(), [d1, d2], 0.15, PARAMS), [d3], 1.0, PARAMS)
    assert a.late_dropped == 0
    assert np.array_equal(a.tracks[0].x, b.tracks[0].x)


def test_two_crossing_obstacles_keep_their_identities():
    # A goes north-east, B goes south-east; at t = 10 s they pass 5 m apart (centre to
    # centre: 1 m between the edges of two 2 m obstacles).
    a = ((-20.0, 10.0), (2.0, 2.0))
    b = ((20.0, 15.0), (-2.0, 2.0))
    observers = ((-40.0, 30.0), (0.0, 0.0))
    state, t = fly([a, b], 3.0, observers=observers)
    ids = {}
    for tr in confirmed_tracks(state, t, PARAMS):
        ids["a" if tr.x[3] > 0 and tr.x[2] > 0 else "b"] = tr.track_id
    assert len(ids) == 2
    state, t = fly([a, b], 17.0, observers=observers, t0=3.0 + 1 / RATE, state=state)
    tracks = {tr.track_id: tr for tr in confirmed_tracks(state, t, PARAMS)}
    assert len(tracks) == 2
    for name, (pos0, vel) in (("a", a), ("b", b)):
        truth = np.array([pos0[0] + vel[0] * t, pos0[1] + vel[1] * t])
        assert np.linalg.norm(tracks[ids[name]].x[:2] - truth) < 0.5


def test_a_confirmed_track_inside_another_ones_disk_is_merged_into_it():
    # A ghost: confirmed on returns 1 m off the true obstacle, with a velocity so different
    # that the state test alone would keep it; solid obstacles cannot overlap like that.
    true = ((30.0, 0.0), (-1.0, 0.0))
    ghost = ((27.8, -3.0), (0.0, 1.0))  # at t = 3 s: 0.8 m from the true obstacle
    state, t = fly([true], 3.0)
    ghost_state, _ = fly([ghost], 1.0, t0=2.0)
    (ghost_track,) = ghost_state.tracks
    assert ghost_track.confirmed
    both = TrackerState(
        tracks=(*state.tracks, msgspec.structs.replace(ghost_track, track_id=99)),
        next_id=100,
        processed_until_s=state.processed_until_s,
    )
    t_next = t + 1 / RATE
    pos = (true[0][0] + true[1][0] * t_next, true[0][1] + true[1][1] * t_next)
    after = ingest(both, [detection((0.0, 0.0), pos, t_next, seq=9999)], t_next + 1.0, PARAMS)
    (kept,) = confirmed_tracks(after, t_next + 1.0, PARAMS)
    assert kept.track_id == state.tracks[0].track_id


def test_several_observers_share_one_track_and_noise_is_filtered():
    pos0, vel = (10.0, 40.0), (0.0, -1.0)
    observers = ((0.0, 0.0), (-6.0, -6.0), (6.0, -6.0))
    state, t = fly([(pos0, vel)], 10.0, observers=observers, noise=(0.2, 0.01))
    (track,) = confirmed_tracks(state, t, PARAMS)
    assert np.linalg.norm(track.x[2:] - vel) < 0.3
    assert len(track.paper) == 3, "the paper's estimate is kept per observer"


def test_radius_from_edges():
    det = detection((0.0, 0.0), (10.0, 0.0), 0.0, radius_m=3.0)
    assert radius_from_edges_m(det) == pytest.approx(3.0)


def test_a_second_return_inside_a_tracks_gate_does_not_seed_a_track():
    state, t = fly([((30.0, 0.0), (0.0, 0.0))], 2.0)
    (track,) = confirmed_tracks(state, t, PARAMS)
    t1 = t + 0.1
    # One observer reports the obstacle twice in one scan (e.g. two edges resolved apart).
    twice = [
        detection((0.0, 0.0), (30.0, 0.0), t1, seq=900),
        detection((0.0, 0.0), (30.0, 0.15), t1, seq=901),
    ]
    after = ingest(state, twice, t1 + PARAMS.reorder_lag_s, PARAMS)
    assert after.gated_out == state.gated_out + 1
    assert after.next_id == state.next_id, "no tentative track was started"
    assert [tr.track_id for tr in after.tracks] == [track.track_id]


def _drifted_observer_returns(params):
    """Three observers refine one track for 3 s; then a fourth, whose own position estimate
    has drifted 1 m (3 sigma of a 0.3 m error), reports the same obstacle for 1 s."""
    obstacle = ((30.0, 0.0), (0.0, 0.0))
    observers = ((0.0, 0.0), (-6.0, -6.0), (6.0, -6.0))
    state, t = fly([obstacle], 3.0, observers=observers, params=params)
    believed, actual = (-1.0, -10.0), (0.0, -10.0)  # the return is placed from `believed`
    started = state.next_id
    dets = []
    for k in range(10):
        tk = t + (k + 1) / RATE
        true = detection(actual, (30.0, 0.0), tk, sender_id=4, seq=2000 + k)
        dets.append(msgspec.structs.replace(true, observer_ne_m=believed))
        state = ingest(state, [dets[-1]], tk, params)
    return ingest(state, [], t + 2.0 + params.reorder_lag_s, params), started


def test_an_observer_whose_own_estimate_drifted_does_not_seed_a_second_track():
    state, started = _drifted_observer_returns(TrackerParams(observer_sigma_m=0.3))
    (track,) = state.tracks
    assert track.observer_hits[4] == 10, "every return of the drifted observer joined it"
    assert state.next_id == started, "no tentative track was started beside it"
    # Without the observer's error in the returns' covariance, they miss the sharp track's
    # gate and start tracks one metre beside the real one.
    state, started = _drifted_observer_returns(TrackerParams(observer_sigma_m=0.0))
    assert state.next_id > started


def test_a_return_goes_to_the_sharp_track_it_came_from_not_to_a_vague_one():
    state, t = fly([((30.0, 0.0), (0.0, 0.0))], 3.0, observers=((0.0, 0.0), (0.0, -8.0)))
    (sharp,) = confirmed_tracks(state, t, PARAMS)
    # A false return 3.5 m away starts a tentative track (speed unknown: metres of gate).
    t1 = t + 0.1
    state = ingest(state, [detection((0.0, 0.0), (30.0, 3.5), t1, seq=3000)], t1, PARAMS)
    t2 = t1 + 0.8
    # The obstacle's next return, 0.8 m off (bearing noise, under 3 sigma), fits both
    # gates; by d² alone the vague track is the nearer.
    ret = detection((0.0, 0.0), (30.0, 0.8), t2, sender_id=1, seq=3001)
    after = ingest(state, [ret], t2 + PARAMS.reorder_lag_s, PARAMS)
    by_id = {tr.track_id: tr for tr in after.tracks}
    assert by_id[sharp.track_id].last_hit_s == pytest.approx(t2)
    assert all(tr.hits == 1 for tr in after.tracks if tr.track_id != sharp.track_id)


def test_false_returns_of_many_observers_do_not_add_up_to_a_track():
    # Five observers each report a false return at the same spot over 1 s: one each. A
    # real obstacle gives each observer a return every scan.
    spot = (20.0, 3.0)
    dets = [
        detection((0.0, 3.0 * o), spot, 0.1 * o, sender_id=o + 1, seq=4000 + o) for o in range(5)
    ]
    state = ingest(TrackerState(), dets, 0.5 + PARAMS.reorder_lag_s, PARAMS)
    assert not confirmed_tracks(state, 0.6, PARAMS)
    assert state.tracks[0].hits == 5, "the returns went to one tentative track"
    one = [detection((0.0, 0.0), spot, 0.1 * k, seq=5000 + k) for k in range(5)]
    state = ingest(TrackerState(), one, 0.5 + PARAMS.reorder_lag_s, PARAMS)
    assert len(confirmed_tracks(state, 0.6, PARAMS)) == 1


_LIKELIHOODS = st.one_of(st.floats(-50.0, 50.0), st.sampled_from([math.inf, -math.inf, math.nan]))


@settings(max_examples=300, deadline=None)
@given(
    cost=st.lists(st.one_of(st.floats(0.0, 30.0), st.just(math.nan)), min_size=1, max_size=6),
    logdet=st.lists(_LIKELIHOODS, min_size=6, max_size=6),
)
def test_one_return_is_associated_as_the_array_rule_would(cost, logdet):
    """The one-return case, done in floats, gives the assignment of the array rule: the
    first track of least ``d² + ln det S`` inside the gate, none if that is not finite."""
    gate = 9.21
    c = np.array([cost])
    ld = np.array([logdet[: len(cost)]])
    nll = np.where(c <= gate, c + ld, np.inf)
    j = int(np.argmin(nll[0]))
    want = {0: j} if np.isfinite(nll[0, j]) else {}
    assert _associate(c, ld, gate) == want
