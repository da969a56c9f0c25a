import numpy as np
import pytest

from service.motion.babble import BabbleConfig, babble, mirror_poses, sample_target
from service.motion.coactivation import Coactivations, coactivations, sign_convention


@pytest.fixture(scope="module")
def corpus(salamander):
    return babble(salamander, BabbleConfig(episodes=12, seed=5))


def test_corpus_has_15_poses_per_kept_episode_and_its_mirror(corpus, salamander):
    assert corpus.kept + corpus.discarded == 12
    assert corpus.kept >= 6
    assert corpus.poses.shape == (2 * 15 * corpus.kept, salamander.dof_count)
    half = len(corpus.poses) // 2
    np.testing.assert_allclose(corpus.poses[half:], mirror_poses(salamander, corpus.poses[:half]))
    assert corpus.mirrored[half:].all() and not corpus.mirrored[:half].any()


def test_babble_is_reproducible(corpus, salamander):
    again = babble(salamander, BabbleConfig(episodes=12, seed=5))
    np.testing.assert_array_equal(again.poses, corpus.poses)
    other = babble(salamander, BabbleConfig(episodes=12, seed=6))
    assert not np.array_equal(other.poses[:15], corpus.poses[:15])


def test_targets_stay_in_range_and_follow_parents(salamander):
    rng = np.random.default_rng(0)
    names = salamander.dof_names
    lo, hi = salamander.babble_angle.T
    followed = 0
    for _ in range(400):
        t = sample_target(salamander, rng)
        assert np.all(t >= lo - 1e-12) and np.all(t <= hi + 1e-12)
        followed += t[names.index("spine_6.yaw")] == t[names.index("spine_5.yaw")]
    assert 0.35 < followed / 400 < 0.65  # probability 0.5
    assert np.all(t[[names.index(f"spine_{k}.roll") for k in range(1, 13)]] == 0)


def test_an_episode_whose_velocities_explode_is_discarded_whole(salamander):
    with pytest.raises(RuntimeError, match="kept no episode of 6"):
        babble(salamander, BabbleConfig(episodes=6, seed=5, max_joint_velocity=0.01))


def test_coactivations_rank_the_corpus(corpus):
    co = coactivations(corpus.poses)
    s = co.singular_values
    assert np.all(np.diff(s) <= 1e-9)
    _, s_ref, vt = np.linalg.svd(corpus.poses, full_matrices=False)
    np.testing.assert_allclose(s, s_ref)
    np.testing.assert_allclose(np.abs(co.basis), np.abs(s_ref[:, None] * vt), atol=1e-9)
    # the salamander babbles in yaw only, so the top coactivations live in the yaw DOFs
    yaw = np.zeros(corpus.poses.shape[1], bool)
    yaw[1::3] = True
    top = co.basis[:4]
    assert np.linalg.norm(top[:, yaw]) > 0.9 * np.linalg.norm(top)
    assert co.explained()[-1] == pytest.approx(1.0)
    u = co.targets(np.array([1.0, -0.5]))
    np.testing.assert_allclose(u, co.basis[0] - 0.5 * co.basis[1])


def test_a_mirrored_corpus_gives_the_same_coactivations_whichever_side_its_last_bits_favour():
    """A mirrored babble's rows weigh a left and a right DOF equally up to rounding; the side that rounding makes
    larger must not choose the row's sign (it did: a committed gait stopped matching its character's babble)."""
    rng = np.random.default_rng(3)
    left_right_centre = rng.normal(size=(40, 3)) * [1.0, 1.0, 0.3]
    corpus = np.vstack([left_right_centre, left_right_centre[:, [1, 0, 2]]])  # each pose and its mirror
    runs = []
    for bias in (1 + 1e-10, 1 - 1e-10):  # the left side a hair larger, then a hair smaller
        co = coactivations(corpus * [bias, 1.0, 1.0])
        antisymmetric = np.abs(co.basis[:, 0] + co.basis[:, 1]) < 1e-6 * np.abs(co.basis[:, 0])
        assert antisymmetric.any()  # a row that moves left against right: the one whose sign a tie decides
        runs.append(co.basis)
    np.testing.assert_allclose(runs[0], runs[1], atol=1e-6)
    assert np.all(sign_convention(runs[0]) == 1)


def test_coactivations_saved_under_another_sign_load_under_todays(corpus, tmp_path):
    co = coactivations(corpus.poses)
    flipped = Coactivations(co.basis * np.where(np.arange(len(co.basis)) % 2, -1.0, 1.0)[:, None], co.singular_values)
    flipped.save(tmp_path / "c.npz")
    np.testing.assert_array_equal(Coactivations.load(tmp_path / "c.npz").basis, co.basis)


def test_episodes_depend_only_on_the_seed_and_their_index(salamander):
    from service.motion.babble import run_episodes

    alone = run_episodes(salamander, BabbleConfig(seed=5), range(3, 6))
    after = run_episodes(salamander, BabbleConfig(seed=5), range(0, 6))[3:]
    for (e, p, _), (f, q, _) in zip(alone, after):
        assert e == f and (p is None) == (q is None)
        if p is not None:
            np.testing.assert_array_equal(p, q)


def test_workers_give_the_same_corpus(corpus, salamander):
    two = babble(salamander, BabbleConfig(episodes=12, seed=5, workers=2))
    np.testing.assert_array_equal(two.poses, corpus.poses)
    np.testing.assert_array_equal(two.episode, corpus.episode)
    assert (two.kept, two.discarded) == (corpus.kept, corpus.discarded)
    assert two.seconds > 0 and two.steps == corpus.steps > 0


def test_corpus_keeps_its_timing_through_save_and_load(corpus, tmp_path):
    from service.motion.babble import BabbleCorpus

    corpus.save(tmp_path / "c.npz")
    back = BabbleCorpus.load(tmp_path / "c.npz")
    assert back.seconds == corpus.seconds and back.steps == corpus.steps and back.config == corpus.config
    assert f"{back.kept} of 12 episodes" in back.summary()


def test_preferred_axis_reshapes_the_ranges(salamander):
    from service.motion.babble import babble_ranges

    names = salamander.dof_names
    own = babble_ranges(salamander)
    np.testing.assert_array_equal(own[0], salamander.babble_angle)
    vertical = babble_ranges(salamander, "vertical")  # Table 6.1 already babbles yaw only
    np.testing.assert_array_equal(vertical[0], own[0])
    lateral = babble_ranges(salamander, "lateral")
    i = names.index("spine_5.pitch")
    assert tuple(lateral[0][i]) == (-0.5, 0.5)  # the yaw range [-1, 1], clipped to the pitch limits
    assert tuple(lateral[1][i]) == (-3.0, 3.0)
    assert tuple(lateral[0][names.index("spine_5.yaw")]) == (0.0, 0.0)
    twist = babble_ranges(salamander, "none")
    for axis in ("roll", "yaw", "pitch"):
        assert np.diff(twist[0][names.index(f"spine_5.{axis}")])[0] > 0
    with pytest.raises(ValueError, match="preferred_axis"):
        babble_ranges(salamander, "diagonal")


def test_the_snake_babbled_laterally_is_the_caterpillar():
    from service.body.character import load

    snake, caterpillar = load("snake"), load("caterpillar")
    config = BabbleConfig(episodes=6, seed=2)
    lateral = babble(snake, BabbleConfig(episodes=6, seed=2, preferred_axis="lateral"))
    np.testing.assert_array_equal(lateral.poses, babble(caterpillar, config).poses)
    vertical = babble(snake, config)
    yaw, pitch = np.arange(1, 27, 3), np.arange(2, 27, 3)
    # snake-like: the corpus bends side to side; caterpillar-like: it bends up and down
    assert np.abs(vertical.poses[:, yaw]).mean() > 5 * np.abs(vertical.poses[:, pitch]).mean()
    assert np.abs(lateral.poses[:, pitch]).mean() > 5 * np.abs(lateral.poses[:, yaw]).mean()


def test_no_preferred_axis_twists_the_spine(salamander):
    names = salamander.dof_names
    roll = [names.index(f"spine_{k}.roll") for k in range(3, 13)]
    own = babble(salamander, BabbleConfig(episodes=6, seed=1, mirror=False))
    free = babble(salamander, BabbleConfig(episodes=6, seed=1, mirror=False, preferred_axis="none"))
    assert np.abs(free.poses[:, roll]).mean() > 3 * np.abs(own.poses[:, roll]).mean()
