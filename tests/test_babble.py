import numpy as np
import pytest

from service.babble import BabbleConfig, babble, mirror_poses, sample_target
from service.coactivation import coactivations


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
