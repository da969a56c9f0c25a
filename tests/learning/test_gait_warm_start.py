"""A gait's training started from another gait's actor (a speed curriculum), on a real snake."""

from dataclasses import replace

import numpy as np
import pytest
from stable_baselines3 import PPO
from stable_baselines3.common.vec_env import DummyVecEnv, VecNormalize

from service.body import character as characters
from service.dance.coactivation_cache import prepared_coactivations
from service.learning.gait_env import GaitEnv
from service.learning.gait_training import (
    GaitTrainingError,
    policy_from_model,
    start_problem,
    train_gait,
    warm_start,
    write_gait_policy,
)
from service.learning.walking import walk
from service.motion.babble import BabbleConfig
from service.motion.gait import (
    GaitError,
    Selection,
    control_space,
    load_gait_policy,
    target_velocity_slice,
)
from tests.learning.test_gait_training import GAIT as SLOW
from tests.learning.test_gait_training import TINY

BABBLE = BabbleConfig(episodes=8)


@pytest.fixture(scope="module")
def start(tmp_path_factory):
    """A snake gait at 0.5 m/s, trained briefly and written as a gait policy file."""
    snake = characters.load("snake")
    home = tmp_path_factory.mktemp("home")
    with pytest.MonkeyPatch.context() as mp:
        mp.setenv("COACTIVE_HOME", str(home))
        coacts, _ = prepared_coactivations(snake, BABBLE)
    basis, gains = control_space(snake, coacts, Selection("top", k=2))
    state = train_gait(snake, basis, gains, tmp_path_factory.mktemp("gait") / "training", SLOW, TINY)
    policy = policy_from_model(state["best_model"], state["best_normalizer"], basis, gains,
                               {"character": "snake", "source_hash": snake.source_hash,
                                "config": SLOW.__dict__, "steps": state["steps"]})
    path = write_gait_policy(tmp_path_factory.mktemp("policy") / "snake-slow.pt", policy)
    return snake, coacts, basis, gains, path, home


def test_a_warm_started_actor_acts_as_its_start_does_on_the_new_target_seen_as_the_old(start):
    snake, _, basis, gains, path, _ = start
    first = load_gait_policy(path)
    fast = replace(SLOW, speed=1.0)
    venv = VecNormalize(DummyVecEnv([lambda: GaitEnv(snake, basis, gains, fast, seed=0)]), gamma=TINY.gamma)
    model = PPO("MlpPolicy", venv, n_steps=64, batch_size=64, seed=3, device="cpu",
                policy_kwargs={"net_arch": list(TINY.net), "log_std_init": TINY.log_std})
    before = policy_from_model(model, venv, basis, gains, {})
    warm_start(model, venv, first, fast)
    after = policy_from_model(model, venv, basis, gains, {})
    target = target_velocity_slice(fast, first.obs_mean.size, basis.shape[0])
    rng = np.random.default_rng(1)
    differs = False
    for _ in range(5):
        seen = (first.obs_mean + rng.normal(size=first.obs_mean.shape) * np.sqrt(first.obs_var)).astype(np.float64)
        told = seen.copy()
        told[target] = seen[target] * np.array([2.0, 1.0])  # the same share of its own target, at twice the speed
        assert np.allclose(after.act(told), first.act(seen), atol=1e-5)
        differs |= not np.allclose(before.act(told), first.act(seen), atol=1e-3)
    assert differs  # a fresh actor does not act so by chance
    assert venv.obs_rms.count == first.meta["steps"]


def test_a_control_space_that_extends_the_starts_begins_with_its_gait_and_the_new_coactivation_at_rest(start):
    snake, coacts, _, _, path, _ = start
    first = load_gait_policy(path)
    wider, wider_gains = control_space(snake, coacts, Selection("manual", indices=[1, 2, 5]))
    assert start_problem(first, snake, wider, wider_gains, SLOW, TINY.net) is None
    venv = VecNormalize(DummyVecEnv([lambda: GaitEnv(snake, wider, wider_gains, SLOW, seed=0)]), gamma=TINY.gamma)
    model = PPO("MlpPolicy", venv, n_steps=64, batch_size=64, seed=3, device="cpu",
                policy_kwargs={"net_arch": list(TINY.net), "log_std_init": TINY.log_std})
    warm_start(model, venv, first, SLOW)
    grown = policy_from_model(model, venv, wider, wider_gains, {})
    rng = np.random.default_rng(2)
    for _ in range(5):
        seen = (first.obs_mean + rng.normal(size=first.obs_mean.shape) * np.sqrt(first.obs_var)).astype(np.float64)
        told = np.r_[seen, rng.uniform(-1, 1)]  # the new coactivation's last action, whatever it was, is not heard
        act = grown.act(told)
        assert act.shape == (3,) and np.allclose(act[:2], first.act(seen), atol=1e-5) and act[2] == 0.0


def test_a_start_of_another_control_space_character_or_clock_is_refused(start):
    snake, coacts, basis, gains, path, _ = start
    first = load_gait_policy(path)
    assert start_problem(first, snake, basis, gains, SLOW, TINY.net) is None
    other, other_gains = control_space(snake, coacts, Selection("manual", indices=[2, 1, 3]))
    assert "control space" in start_problem(first, snake, other, other_gains, SLOW, TINY.net)  # not its rows first
    fewer, fewer_gains = control_space(snake, coacts, Selection("top", k=1))
    assert "control space" in start_problem(first, snake, fewer, fewer_gains, SLOW, TINY.net)
    assert "another character file" in start_problem(first, characters.load("caterpillar"), basis, gains, SLOW,
                                                     TINY.net)
    assert "clock" in start_problem(first, snake, basis, gains, replace(SLOW, clock_hz=0.0), TINY.net)
    assert "layers" in start_problem(first, snake, basis, gains, SLOW, (32, 32))
    with pytest.raises(GaitTrainingError, match="both"):
        train_gait(snake, basis, gains, path.parent / "x", SLOW, TINY, start=first)


@pytest.mark.slow
def test_walk_trains_from_the_start_asked_for_and_reuses_only_a_gait_trained_from_it(start, tmp_path, monkeypatch):
    _, _, _, _, path, home = start
    monkeypatch.setenv("COACTIVE_HOME", str(home))
    settings = {"selection": Selection("top", k=2), "seconds": 1.0, "train": TINY, "babble": BABBLE,
                "episode_seconds": 1.0, "axial_friction": 0.2}
    plain = walk("snake", 1.0, tmp_path / "plain.usda", **settings)
    assert plain.policy["origin"] == "trained" and "start_from" not in plain.policy
    warm = walk("snake", 1.0, tmp_path / "warm.usda", start_from=path, **settings)
    assert warm.policy["origin"] == "trained"  # the cached gait of this key was not trained from the file
    assert warm.policy["start_from"].startswith("snake-slow.pt@")
    again = walk("snake", 1.0, tmp_path / "again.usda", start_from=path, **settings)
    assert again.policy["origin"] == "cached" and again.policy["start_from"] == warm.policy["start_from"]
    assert walk("snake", 1.0, tmp_path / "any.usda", **settings).policy["origin"] == "cached"  # any gait of the key
    with pytest.raises(GaitError, match="--policy"):
        walk("snake", 1.0, tmp_path / "both.usda", policy=path, start_from=path, **settings)
    with pytest.raises(GaitError, match="control space"):
        walk("snake", 1.0, tmp_path / "wider.usda", start_from=path,
             **{**settings, "selection": Selection("manual", indices=[3, 1, 2])})
    with pytest.raises(GaitError, match="--auto"):
        walk("snake", 1.0, tmp_path / "auto.usda", start_from=path, **{**settings, "selection": Selection("auto", k=2)})
    assert not (tmp_path / "both.usda").exists() and not (tmp_path / "wider.usda").exists()
