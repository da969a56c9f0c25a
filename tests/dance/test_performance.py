import numpy as np
import pytest

from service.dance.performance import (
    Score,
    beat_alignment_score,
    beat_position,
    kinematic_beats,
    measure_lags,
    move_phase,
    perform,
)
from service.motion.moves import move_pose


def test_beat_position_interpolates_and_extrapolates():
    beats = np.array([1.0, 1.5, 2.0, 3.0])
    np.testing.assert_allclose(beat_position(beats, [1.0, 1.25, 2.5, 3.0, 4.0, 0.5]), [0, 0.5, 2.5, 3, 4, -1])


def test_the_fastest_dofs_are_at_an_extreme_on_each_beat():
    single = np.array([[0.4, 1.0], [0.0, 0.0]])
    double = np.array([[0.4, 1.0], [0.3, 2.0]])
    for b in range(6):
        np.testing.assert_allclose(np.abs(move_pose(single, move_phase(b, single))), [0.4, 0.0], atol=1e-12)
        assert abs(move_pose(double, move_phase(b, double))[1]) == pytest.approx(0.3)


def test_beat_alignment_score():
    beats = np.arange(0, 10, 0.5)
    assert beat_alignment_score(beats, beats) == pytest.approx(1.0)
    assert beat_alignment_score(beats, beats + 0.05) == pytest.approx(np.exp(-0.5))
    assert beat_alignment_score(beats, beats + 0.25) < 1e-5  # off-beat
    assert beat_alignment_score(beats, []) == 0.0


def test_kinematic_beats_are_speed_minima():
    t = np.arange(0, 4, 1 / 120)
    speed = np.abs(np.cos(np.pi * t / 0.5))  # slowest at 0.25, 0.75, ...
    kb = kinematic_beats(t, speed)
    np.testing.assert_allclose(kb, np.arange(0.25, 3.9, 0.5), atol=1 / 120 + 1e-9)


def _score(moves, tempo=120.0, seconds=12.0):
    interval = 60 / tempo
    beats = np.arange(0.5, seconds, interval)
    counts = (len(beats) - 1) // 4
    return Score(beats=beats, count_beats=np.array([[4 * i, 4 * i + 4] for i in range(counts)]),
                 moves=[moves[i % len(moves)] for i in range(counts)], duration=seconds)


def test_targets_switch_only_at_eight_count_boundaries(salamander_moves):
    score = _score(salamander_moves.moves[:2])
    # mid-count targets are the count's own move; at a boundary they blend
    t_mid = score.beats[2] + 0.01
    b = beat_position(score.beats, t_mid)
    m0 = salamander_moves.moves[0]
    np.testing.assert_allclose(score.target(t_mid), move_pose(m0, move_phase(b, m0)))
    m1 = salamander_moves.moves[1]
    t_next = score.beats[6]
    b = beat_position(score.beats, t_next)
    np.testing.assert_allclose(score.target(t_next), move_pose(m1, move_phase(b, m1)))
    assert np.allclose(score.target(0.0), 0.0, atol=1e-9)  # at rest before the first count's ease-in


def test_the_dance_comes_to_rest_a_beat_after_its_last_count_when_the_song_goes_on(salamander_moves):
    """The last move is danced for its own count, not on through an outro it was never validated for."""
    move = salamander_moves.moves[0]
    beats = 0.5 * np.arange(1, 30)
    count_beats = np.array([[1, 9], [9, 17]])
    long = Score(beats=beats, count_beats=count_beats, moves=[move, move], duration=14.0)
    short = Score(beats=beats, count_beats=count_beats, moves=[move, move], duration=float(beats[17]))
    during = np.linspace(beats[10], beats[16], 50)
    np.testing.assert_array_equal(long.targets(during), short.targets(during))
    assert np.abs(long.targets(during)).max() > 0.1
    after = np.linspace(beats[18] + 1e-6, 14.0, 50)  # a beat after the last count ends
    assert np.abs(long.targets(after)).max() == 0.0
    assert np.abs(long.targets([beats[17] + 0.25])).max() > 0.0  # easing out over that beat


def test_a_songs_whole_grid_dances_its_pickup_and_tail_beats_and_then_comes_to_rest(salamander_moves):
    """A song's beats before its first downbeat play the first count's move (a pickup), and the beats
    left after its last whole count play the last count's move, so the dance starts and ends with the music."""
    first, last = salamander_moves.moves[0], salamander_moves.moves[1]
    beats = 0.5 + 0.5 * np.arange(22)  # beats 0-2 a pickup, counts on 3-10 and 11-18, beats 19-21 a tail
    count_beats = np.array([[3, 11], [11, 19]])
    counts_only = Score(beats=beats, count_beats=count_beats, moves=[first, last], duration=14.0)
    whole = Score(beats=beats, count_beats=count_beats, moves=[first, last], duration=14.0, whole_grid=True)
    for t in (beats[0], beats[1] + 0.1, beats[2]):  # the pickup: the first move, full amplitude
        b = beat_position(beats, t)
        np.testing.assert_allclose(whole.target(t), move_pose(first, move_phase(b, first)), atol=1e-9)
        assert np.abs(whole.target(t)).max() > 0.05
        assert np.abs(counts_only.target(t)).max() == 0.0  # without the whole grid: still until the ease-in
    for t in (beats[19], beats[20] + 0.1, beats[21]):  # the tail: the last move, full amplitude
        b = beat_position(beats, t)
        np.testing.assert_allclose(whole.target(t), move_pose(last, move_phase(b, last)), atol=1e-9)
    after = np.linspace(beats[21] + 0.5 + 1e-6, 14.0, 50)  # a beat after the grid's last beat
    assert np.abs(whole.targets(after)).max() == 0.0
    during = np.linspace(beats[4], beats[17], 80)  # inside the counts the two scores are one dance
    np.testing.assert_array_equal(whole.targets(during), counts_only.targets(during))
    assert whole.dance_span() == (float(beats[0]), float(beats[21]))
    assert counts_only.dance_span() == (float(beats[3]), float(beats[19]))


def test_a_switch_lands_on_the_counts_first_beat_at_rest_in_the_new_moves_extreme(salamander_moves):
    """The "one" of each count is an extreme pose like any other beat: the fade into the new
    move is over by then, so the target is the new move's beat pose and momentarily still."""
    score = _score(salamander_moves.moves[:2])
    h = 1e-4
    mid_swing = []
    for c in range(1, len(score.moves)):
        t = score.beats[score.count_beats[c, 0]]
        move = score.moves[c]
        np.testing.assert_allclose(score.target(t), move_pose(move, move_phase(beat_position(score.beats, t), move)),
                                   atol=1e-9)
        speed = np.abs(score.target(t + h) - score.target(t - h)) / (2 * h)
        half = t - 0.5 * (score.beats[1] - score.beats[0])  # halfway through the fade: blending and swinging
        mid_swing.append(np.abs(score.target(half + h) - score.target(half - h)).max() / (2 * h))
        assert speed.max() < 1e-3 * mid_swing[-1]
    # the blend itself is smooth: no jump anywhere across a boundary
    t = np.linspace(score.beats[3], score.beats[5], 2001)
    steps = np.abs(np.diff(score.targets(t), axis=0)).max()
    assert steps < 2 * max(mid_swing) * (t[1] - t[0])


def test_dof_targets_take_each_dof_at_its_own_time_exactly_as_targets_would(salamander_moves):
    """The stage drives each joint from its own clock through dof_targets; it must agree with whole-pose targets."""
    score = _score(salamander_moves.moves[:3])
    d = salamander_moves.moves[0].shape[0]
    rng = np.random.default_rng(4)
    times = rng.uniform(-0.5, score.duration + 0.5, (40, d))
    times[:5] = score.beats[4]  # whole rows on one time, and boundaries where moves cross-fade
    times[5:8, ::2] = score.beats[5] + 0.01
    per_dof = score.dof_targets(times, lead=0.02)
    whole = np.stack([score.targets(times[:, j], lead=0.02)[:, j] for j in range(d)], axis=1)
    assert np.array_equal(per_dof, whole)
    assert np.abs(per_dof).max() > 0.1  # the moves do move


def test_a_control_steps_few_rows_get_the_floats_of_one_pass_over_the_whole_song(salamander_moves):
    """A stage asks for ten rows at a time, mostly inside one count, where dof_targets leaves out the
    fades and the envelope; through counts, fades, the ease-in and the ease-out those rows must be
    exactly what one evaluation over the whole song (every term computed) gives."""
    score = _score(salamander_moves.moves[:3])
    d = salamander_moves.moves[0].shape[0]
    rng = np.random.default_rng(5)
    starts = np.arange(-0.3, score.duration + 0.3, 0.011)
    blocks = starts[:, None, None] + rng.uniform(0, 1 / 30, (len(starts), 10, d))
    one_pass = score.dof_targets(blocks.reshape(-1, d), lead=0.02).reshape(blocks.shape)
    assert np.array_equal(np.stack([score.dof_targets(b, lead=0.02) for b in blocks]), one_pass)
    assert np.abs(one_pass).max() > 0.1


def test_performance_stays_up_and_leading_the_clock_moves_the_body_onto_the_beat(salamander, salamander_moves):
    moves = salamander_moves.moves
    lag, lags = measure_lags(salamander, moves)
    assert 0.0 < lag < 0.3
    assert lags.shape == (len(moves),) and (lags >= 0).all() and (lags < 0.3).all()
    assert lags.min() <= lag <= lags.max()
    score = _score(moves, tempo=120, seconds=12.0)
    scores = {}
    for name, sc, lead in (("unled", score, 0.0), ("one lag", score, lag)):
        perf = perform(salamander, sc, lead=lead)
        assert not perf.fell, perf.fall_reason
        assert perf.link_positions.shape == (len(perf.frame_times), 17, 3)
        assert perf.frame_times[-1] == pytest.approx(12.0, abs=1 / 30)
        # the joint angles at each frame follow the clock's targets (behind them by the PD lag)
        assert perf.joint_angles.shape == (len(perf.frame_times), salamander.dof_count)
        target = sc.targets(perf.frame_times, lead)
        moving = target.std(axis=0) > 0.05
        follows = [np.corrcoef(perf.joint_angles[:, j], target[:, j])[0, 1] for j in np.flatnonzero(moving)]
        assert moving.any() and np.median(follows) > 0.5
        inside = score.beats[(score.beats > score.beats[4]) & (score.beats < score.beats[score.count_beats[-1, 1] - 1])]
        scores[name] = beat_alignment_score(inside, kinematic_beats(perf.speed_times, perf.body_speed))
    assert scores["one lag"] > scores["unled"]


def test_a_moves_own_lag_is_its_own_whatever_plays_before_it(salamander):
    """Two moves that trail their targets by different amounts, measured in either order."""
    slow = np.zeros((salamander.dof_count, 2))
    quick = np.zeros((salamander.dof_count, 2))
    for k in range(1, 13):
        slow[salamander.dof_names.index(f"spine_{k}.yaw")] = [0.12, 1.0]
        quick[salamander.dof_names.index(f"spine_{k}.yaw")] = [0.05, 2.0]
    lag, lags = measure_lags(salamander, [slow, quick])
    again, swapped = measure_lags(salamander, [quick, slow])
    np.testing.assert_allclose(swapped[::-1], lags, atol=1 / 120 + 1e-9)  # one speed sample
    assert abs(lags[0] - lags[1]) > 0.02
    two_processes = measure_lags(salamander, [slow, quick], workers=2)  # a process per tempo
    assert two_processes[0] == lag
    np.testing.assert_array_equal(two_processes[1], lags)


def test_each_counts_move_runs_ahead_by_its_own_lead_and_the_fades_keep_the_common_clock(salamander_moves):
    moves = salamander_moves.moves[:2]
    plain = _score(moves)
    leads = np.array([0.03 if i % 2 else -0.02 for i in range(len(plain.moves))])
    led = Score(plain.beats, plain.count_beats, plain.moves, plain.duration, leads=leads)
    t_mid = plain.beats[2] + 0.01  # inside the first count, a move 0 count led by -20 ms
    b = beat_position(plain.beats, t_mid + 0.05 - 0.02)
    np.testing.assert_allclose(led.target(t_mid, 0.05), move_pose(moves[0], move_phase(b, moves[0])))
    np.testing.assert_allclose(led.targets([t_mid], 0.05, led=False)[0], plain.target(t_mid, 0.05))
    # on a count's first beat the fade has settled: the new move alone, at its own lead
    t_one = plain.beats[4]
    b = beat_position(plain.beats, t_one + 0.03)
    np.testing.assert_allclose(led.target(t_one), move_pose(moves[1], move_phase(b, moves[1])), atol=1e-12)
    # mid-fade each move takes its own phase under the weights of the common clock
    t_fade = plain.beats[3] + 0.25
    w = plain.target(t_fade)
    assert not np.allclose(led.target(t_fade), w)
    # per-row leads: PD target rows and pose rows in one pass are what separate calls give
    d = moves[0].shape[0]
    rows = np.stack([np.full(d, t) for t in (t_mid, t_one, t_fade, t_mid, t_fade)])
    mask = np.array([True, True, True, False, False])
    one_pass = led.dof_targets(rows, 0.01, mask)
    np.testing.assert_array_equal(one_pass[mask], led.dof_targets(rows[mask], 0.01))
    np.testing.assert_array_equal(one_pass[~mask], led.dof_targets(rows[~mask], 0.01, False))
    np.testing.assert_array_equal(led.dof_targets(rows[~mask], 0.01, False), plain.dof_targets(rows[~mask], 0.01))


def test_a_fall_is_detected_and_timed(salamander):
    roll = np.zeros((48, 2))
    rolls = [salamander.dof_names.index(f"spine_{k}.roll") for k in range(1, 13)]
    roll[rolls] = [0.45, 1.0]
    roll[[salamander.dof_names.index(f"spine_{k}.pitch") for k in range(1, 4)]] = [-0.4, 1.0]
    perf = perform(salamander, _score([roll], seconds=6.0))
    assert perf.fell and 0.0 < perf.fall_time < 6.0
    assert perf.fall_reason
