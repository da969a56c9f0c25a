"""The dance controller's environment: a real pybullet world under per-joint phase clocks."""

import numpy as np
import pytest
from gymnasium.utils.env_checker import check_env

from service.dance.controller import ControlConfig
from service.dance.performance import beat_position
from service.learning.dance_env import PRACTICE_COUNT_BEATS, DanceEnv, practice_pool, practice_score

LEAD = 0.033


MOVE_LEADS = np.array([0.02, -0.015, 0.0, 0.03])  # each move's own lag beyond LEAD


@pytest.fixture()
def env(salamander, salamander_moves):
    e = DanceEnv(salamander, np.array(salamander_moves.moves), lead=LEAD, seed=0, move_leads=MOVE_LEADS)
    yield e
    e.close()


def test_passes_gymnasiums_env_checker(env):
    check_env(env, skip_render_check=True)


def test_practice_episodes_follow_the_curriculum(salamander_moves):
    moves = np.array(salamander_moves.moves)
    cfg = ControlConfig()
    first = practice_score(np.random.default_rng(0), moves, 0, cfg)
    assert len(first.moves) == 1 and first.count_beats.tolist() == [[1, 1 + PRACTICE_COUNT_BEATS]]
    hard = practice_score(np.random.default_rng(0), moves, 2, cfg)
    assert len(hard.moves) == 4 and hard.count_beats[-1, 1] - hard.count_beats[0, 0] == 32
    # counts abut, so moves switch exactly at count boundaries
    assert (hard.count_beats[1:, 0] == hard.count_beats[:-1, 1]).all()
    tempi = [60 / np.median(np.diff(practice_score(np.random.default_rng(s), moves, 0, cfg).beats)) for s in range(20)]
    assert min(tempi) >= cfg.tempo_range[0] * 0.97 and max(tempi) <= cfg.tempo_range[1] * 1.03
    assert np.ptp(tempi) > 30  # tempo is drawn, not fixed
    leads = np.array([0.01, 0.02, 0.03, 0.04])
    led = practice_score(np.random.default_rng(0), moves, 2, cfg, leads)
    picked = [next(i for i, m in enumerate(moves) if np.array_equal(m, move)) for move in led.moves]
    np.testing.assert_array_equal(led.leads, leads[picked])


def test_bounded_actions_never_run_a_clock_backward_nor_jerk_it_forward(env):
    env.reset(seed=1)
    st = env.stage
    rng = np.random.default_rng(0)
    span = env.config.max_offset * st._interval
    for i in range(60):
        before = st.clocks.copy()
        action = rng.choice([-5.0, -1.0, 0.0, 1.0, 5.0], size=env.action_space.shape)  # beyond the box too
        env.step(action)
        step = st.clocks - before
        slack = env.config.rate_bound + env.config.max_offset
        assert (step >= (1 - slack) * st.dt - 1e-9).all() and (step > 0).all()
        assert (step <= (1 + slack) * st.dt + 1e-9).all()
        assert (np.abs(st.clocks - (st.t + LEAD)) <= span + 1e-9).all()


def test_beat_feedback_keeps_every_clock_running_forward_within_its_bounds(salamander, salamander_moves):
    from service.dance.controller import FEEDBACK_SPAN

    env = DanceEnv(salamander, np.array(salamander_moves.moves), lead=LEAD, seed=0, move_leads=MOVE_LEADS,
                   level=1, config=ControlConfig(beat_feedback=1.0))
    try:
        env.reset(seed=1)
        st = env.stage
        rng = np.random.default_rng(0)
        cfg, span = env.config, (env.config.max_offset + FEEDBACK_SPAN) * st._interval
        led = []
        for _ in range(int(st.score.duration / st.dt) - 1):
            before = st.clocks.copy()
            env.step(rng.choice([-5.0, -1.0, 0.0, 1.0, 5.0], size=env.action_space.shape))
            step = st.clocks - before
            assert (step > 0.05 * st.dt).all()
            assert (step <= (1 + cfg.rate_bound + cfg.max_offset + 0.3) * st.dt).all()
            assert (np.abs(st.clocks - (st.t + LEAD)) <= span + 1e-9).all()
            led.append(np.abs(st._pose_lead_now).max())
        assert max(led) > 0.005  # the body's timing errors were fed back
        assert len(st.beat_errors) == len(st.beat_scores) > 8
        sigma = cfg.beat_sigma
        judged = [(s, e) for s, e in zip(st.beat_scores, st.beat_errors) if np.isfinite(e)]
        np.testing.assert_allclose([s for s, _ in judged], [np.exp(-e * e / (2 * sigma**2)) for _, e in judged])
    finally:
        env.close()


def test_beat_feedback_leads_the_pose_the_body_was_late_on_at_its_next_beat(salamander, salamander_moves):
    env = DanceEnv(salamander, np.array(salamander_moves.moves), lead=LEAD, seed=0, level=1,
                   config=ControlConfig(beat_feedback=0.5))
    try:
        env.reset(seed=4)
        st = env.stage
        start = int(st.score.count_beats[0, 0])
        late = start + 1  # the count's second beat; its pose comes again two beats on
        while st.t < st.score.beats[late] + 0.5 * st._interval:  # when it is judged
            env.step(np.zeros(env.action_space.shape))
        st._pose_lead[:] = 0.0
        st._feed_back(late, 0.03)
        st._feed_back(start + PRACTICE_COUNT_BEATS - 2, 0.03)  # its next beat of that pose is the next count's: ignored
        np.testing.assert_allclose(st._pose_lead[late % 2], 0.015)
        np.testing.assert_allclose(st._pose_lead[(late + 1) % 2], 0.0)
        lead_at = {}
        while st.t < st.score.beats[late + 3]:
            env.step(np.zeros(env.action_space.shape))
            st._next_judged = len(st.score.beats)  # only the error fed above
            for b in (late + 1, late + 2):
                if abs(st.t + LEAD - st.score.beats[b]) < st.dt / 2:
                    lead_at[b] = float((st.clocks - st.t - LEAD).mean())
        assert lead_at[late + 2] == pytest.approx(0.015, abs=0.002)  # the late pose, led
        assert abs(lead_at[late + 1]) < 0.002  # the other pose, not
        assert st._pose_lead[late % 2] == 0.015
    finally:
        env.close()


def into_the_dance(character, moves, config: ControlConfig) -> tuple[DanceEnv, DanceEnv]:
    """An env with `config` and one with the defaults, on the same episode, played with action 0 to its third
    beat, where the targets are away from rest."""
    envs = (DanceEnv(character, moves, lead=LEAD, seed=0, level=1, config=config),
            DanceEnv(character, moves, lead=LEAD, seed=0, level=1))
    for e in envs:
        e.reset(seed=3)
    while envs[0].stage.t < envs[0].stage.score.beats[2]:
        for e in envs:
            e.step(np.zeros(e.action_space.shape))
    return envs


def test_the_residual_action_corrects_each_pd_target_by_its_share_and_zero_is_the_clock(salamander, salamander_moves):
    corrected, bare = into_the_dance(salamander, np.array(salamander_moves.moves), ControlConfig(residual=0.3))
    try:
        c, b = corrected.stage, bare.stage
        j, d = len(salamander.joints), salamander.dof_count
        assert corrected.action_space.shape == (j + d,) and bare.action_space.shape == (j,)
        np.testing.assert_array_equal(c.last_targets, b.last_targets)  # action 0 played the same dance so far
        push = np.linspace(-1.0, 1.0, d)
        c.advance(np.r_[np.zeros(j), push])
        b.advance(np.zeros(j))
        np.testing.assert_allclose(c.last_targets - b.last_targets, 0.3 * push, atol=1e-9)
        c.advance(np.r_[np.zeros(j), 3 * push])  # bounded like the clock action: at most the residual per DOF
        b.advance(np.zeros(j))
        np.testing.assert_allclose(c.last_targets - b.last_targets, 0.3 * np.clip(3 * push, -1, 1), atol=1e-9)
        with pytest.raises(ValueError, match=f"must hold {j + d} values"):
            c.advance(np.zeros(j))
    finally:
        corrected.close()
        bare.close()


def test_the_amplitude_curriculum_practises_calm_moves_first(salamander_moves):
    moves = np.array(salamander_moves.moves)
    tiers = np.array([0, 1, 2, 2])
    for level, allowed in ((0, {0}), (1, {0, 1}), (2, {0, 1, 2, 3})):
        assert set(practice_pool(tiers, level, 4)) == allowed
        seen = set()
        for seed in range(30):
            score = practice_score(np.random.default_rng(seed), moves, level, ControlConfig(), move_tiers=tiers)
            seen |= {next(i for i, m in enumerate(moves) if np.array_equal(m, move)) for move in score.moves}
        assert seen == allowed
    np.testing.assert_array_equal(practice_pool(None, 0, 4), np.arange(4))  # a calm vocabulary: every move


def test_balance_reflex_turns_the_midline_rolls_against_a_sideways_tilt_and_nothing_else(salamander, salamander_moves):
    reflexed, bare = into_the_dance(salamander, np.array(salamander_moves.moves), ControlConfig(balance_reflex=0.4))
    zero = np.zeros(reflexed.action_space.shape)
    try:
        r, b = reflexed.stage, bare.stage
        midline = [i for i, n in enumerate(salamander.dof_names)
                   if n.endswith(".roll") and n.split(".")[0] not in salamander.mirror_joints]
        assert midline and len(midline) < sum(n.endswith(".roll") for n in salamander.dof_names)  # legs left alone
        for angle, side in ((0.0, 0.0), (np.pi / 6, 0.5), (-np.pi / 6, -0.5)):
            # the root read as rolled about its forward axis: the lateral axis' z is sin(angle)
            rolled = np.array([np.sin(angle / 2), 0.0, 0.0, np.cos(angle / 2)])
            r.sensed["orn"][0] = rolled
            b.sensed["orn"][0] = rolled
            r.advance(zero)
            b.advance(zero)
            expected = np.zeros(salamander.dof_count)
            expected[midline] = 0.4 * side
            np.testing.assert_allclose(r.last_targets - b.last_targets, expected, atol=1e-9)
    finally:
        reflexed.close()
        bare.close()


def test_balance_guard_shrinks_the_move_toward_rest_only_while_the_root_tips(salamander, salamander_moves):
    guarded, bare = into_the_dance(salamander, np.array(salamander_moves.moves), ControlConfig(balance_guard=0.8))
    zero = np.zeros(guarded.action_space.shape)
    try:
        g, b = guarded.stage, bare.stage
        assert g.guard == 1.0  # upright: the move untouched
        np.testing.assert_array_equal(g.last_targets, b.last_targets)
        assert np.abs(b.last_targets).max() > 0.05
        # the root read as tipped 60 degrees: up-axis z 0.5, under the guard's band, so the move heads to rest
        tipped = np.array([np.sin(np.pi / 6), 0.0, 0.0, np.cos(np.pi / 6)])
        shares = []
        for _ in range(9):
            g.sensed["orn"][0] = tipped
            b.sensed["orn"][0] = tipped
            g.advance(zero)
            b.advance(zero)
            shares.append(g.guard)
            np.testing.assert_allclose(g.last_targets, g.guard * b.last_targets, atol=1e-12)
        assert shares == sorted(shares, reverse=True) and shares[-1] < 0.05
        # righted, it grows back, more slowly than it shrank
        for _ in range(3):
            g.advance(zero)
        assert shares[-1] < g.guard < 0.5
    finally:
        guarded.close()
        bare.close()


def test_zero_action_is_exactly_the_open_loop_beat_clock(env):
    env.reset(seed=2)
    st = env.stage
    assert st.score.leads is not None and (st.score.leads != 0).all()
    moved = []
    for _ in range(40):
        env.step(np.zeros(env.action_space.shape))
        np.testing.assert_allclose(st.last_targets, st.score.target(st.t, LEAD), atol=1e-9)
        moved.append(np.abs(st.last_targets - st.score.targets([st.t], LEAD, led=False)[0]).max())
    assert max(moved) > 1e-3  # the move's own lead is in the PD targets


def test_the_stages_readings_are_the_worlds_own(env):
    """The stage senses both bodies once per control step and hands its readings on (the kinematic
    target's joint targets, the body's link speeds) instead of asking pybullet again."""
    env.reset(seed=3)
    st = env.stage
    rng = np.random.default_rng(0)
    for _ in range(20):
        env.step(rng.uniform(-1, 1, env.action_space.shape))
        np.testing.assert_allclose(st.link_speeds(), st.world.link_speeds(), rtol=1e-12, atol=1e-12)
        angles, _ = st.kinematic.joint_state()
        # the target is the Score's pose at song time t: no lead, neither the clock's nor the move's own
        pose = st.score.targets([st.t], 0.0, led=False)[0]
        np.testing.assert_allclose(angles, np.clip(pose, st.character.lower, st.character.upper), atol=1e-6)


def test_reward_is_in_unit_interval_and_its_imitation_prefers_the_clock_to_random_flailing(env):
    def episode(pick, seed):
        env.reset(seed=seed)
        rewards, pose = [], []
        for _ in range(90):
            _, r, term, trunc, info = env.step(pick())
            assert 0.0 <= r <= 1.0 and all(0.0 <= v <= 1.0 for v in info["terms"].values())
            rewards.append(r)
            pose.append(info["terms"]["pose"])
            if term or trunc:
                break
        return np.mean(rewards), np.mean(pose)

    rng = np.random.default_rng(0)
    clock, clock_pose = episode(lambda: np.zeros(env.action_space.shape), 3)
    _, flail_pose = episode(lambda: rng.choice([-1.0, 1.0], size=env.action_space.shape), 3)
    assert clock > 0.5
    assert clock_pose > flail_pose


def test_beat_term_scores_each_danced_beat_by_the_bodys_nearest_slowest_moment(env):
    """The body's speed is given a minimum 20 ms after every beat; the term must resolve it below one control step."""
    env.reset(seed=7)
    st = env.stage
    beats = st.score.beats
    t = np.arange(0.0, beats[-1], st.dt)
    phase = np.interp(t - 0.02, beats, np.arange(len(beats)))
    st._speed_t, st._speed, st.beat_scores = list(t[:-1]), list(1.0 - np.cos(2 * np.pi * phase[:-1])), []
    st._next_judged, st.t = int(st.score.count_beats[0, 0]), float(t[-1])
    st._judge_beats()
    danced = st.score.count_beats[-1, 1] - st.score.count_beats[0, 0] + 1
    assert len(st.beat_scores) == danced
    expected = np.exp(-0.02**2 / (2 * env.config.beat_sigma**2))
    np.testing.assert_allclose(st.beat_scores, expected, atol=0.03)


def test_beat_term_rewards_a_clock_that_puts_the_body_on_the_beat(env):
    """Held a tenth of a beat behind the clock, the salamander's slowest moments miss the beats."""
    def beat_term(action, seed=8):
        env.reset(seed=seed)
        done, terms = False, []
        while not done:
            _, _, terminated, truncated, info = env.step(np.full(env.action_space.shape, action))
            terms.append(info["terms"]["beat"])
            done = terminated or truncated
        assert terms[0] == 0.0  # nothing judged before the first beat
        return float(np.mean(env.stage.beat_scores))

    assert beat_term(0.0) > beat_term(-0.5) + 0.2


def test_flipping_the_body_over_ends_the_episode(env):
    env.reset(seed=4)
    w = env.stage.world
    pos, _ = w.root_pose()
    w.client.resetBasePositionAndOrientation(w.body, (pos + [0, 0, 0.3]).tolist(), [1.0, 0.0, 0.0, 0.0])
    _, _, terminated, truncated, info = env.step(np.zeros(env.action_space.shape))
    assert terminated and not truncated
    assert info["failure"] and info["survived"] is False


def test_centre_of_mass_far_from_the_target_ends_the_episode(env):
    env.reset(seed=4)
    w = env.stage.world
    pos, orn = w.root_pose()
    w.client.resetBasePositionAndOrientation(w.body, (pos + [0, 0, 1.5]).tolist(), orn.tolist())
    _, _, terminated, _, info = env.step(np.zeros(env.action_space.shape))
    assert terminated and "centre of mass" in info["failure"]


def test_low_cumulative_reward_ends_the_episode_after_the_first_beat(salamander, salamander_moves):
    strict = DanceEnv(salamander, np.array(salamander_moves.moves), lead=LEAD,
                      config=ControlConfig(rho=0.999), seed=5)
    try:
        steps, info, terminated = 0, {}, False
        while not terminated:
            _, _, terminated, truncated, info = strict.step(np.zeros(strict.action_space.shape))
            steps += 1
            assert not truncated
        assert "rho" in info["failure"]
        assert strict.stage.t > 1.5 * strict.stage._interval
    finally:
        strict.close()


def test_a_clean_episode_is_truncated_at_the_end_of_its_beats(env):
    env.reset(seed=6)
    done = False
    while not done:
        _, _, terminated, truncated, info = env.step(np.zeros(env.action_space.shape))
        done = terminated or truncated
    assert truncated and info["survived"]
    assert beat_position(env.stage.score.beats, env.stage.t) >= env.stage.score.count_beats[-1, 1]


def test_same_seed_same_episode(salamander, salamander_moves):
    def run(seed):
        e = DanceEnv(salamander, np.array(salamander_moves.moves), lead=LEAD, level=1)
        try:
            rng = np.random.default_rng(9)
            out = []
            for ep in range(2):  # the second episode starts from the restored rest state
                obs, _ = e.reset(seed=seed + ep)
                out.append(obs)
                for _ in range(25):
                    obs, r, *_ = e.step(rng.uniform(-1, 1, e.action_space.shape))
                    out.append(np.append(obs, r))
            return np.concatenate(out)
        finally:
            e.close()

    a, b, c = run(11), run(11), run(12)
    np.testing.assert_allclose(a, b, atol=1e-6)
    assert not np.allclose(a, c)


def test_moves_of_another_character_are_refused(salamander):
    with pytest.raises(ValueError, match="moves must be"):
        DanceEnv(salamander, np.zeros((2, 3, 2)))
    with pytest.raises(ValueError, match="one lead per move"):
        DanceEnv(salamander, np.zeros((2, salamander.dof_count, 2)), move_leads=np.zeros(3))
