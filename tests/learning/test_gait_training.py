"""Gait training end to end on a real snake: PPO with a fixed covariance, export, a player without SB3, resume."""

from dataclasses import asdict

import numpy as np
import pytest

from service import store
from service.body import character as characters
from service.dance.coactivation_cache import prepared_coactivations
from service.learning.gait_training import (
    GaitTrainConfig,
    GaitTrainingError,
    export_gait_policy,
    policy_from_model,
    resumable_steps,
    train_gait,
)
from service.learning.walking import (
    GAITS,
    character_training,
    find_policy,
    gait_key,
    gait_settings,
    train_budget,
    walk,
)
from service.motion.babble import BabbleConfig
from service.motion.coactivation import sign_convention
from service.motion.gait import GaitConfig, GaitError, Selection, control_space, load_gait_policy, play_gait

TINY = GaitTrainConfig(steps=256, n_steps=128, batch_size=64, epochs=2, checkpoint_every=128, judge_seconds=1.0,
                       log_std=-1.0)
GAIT = GaitConfig(speed=0.5, episode_seconds=1.0, axial_friction=0.2)


@pytest.fixture(scope="module")
def trained(tmp_path_factory):
    snake = characters.load("snake")
    with pytest.MonkeyPatch.context() as mp:
        mp.setenv("COACTIVE_HOME", str(tmp_path_factory.mktemp("home")))
        coacts, _ = prepared_coactivations(snake, BabbleConfig(episodes=8))
    basis, gains = control_space(snake, coacts, Selection("top", k=2))
    folder = tmp_path_factory.mktemp("gait") / "training"
    state = train_gait(snake, basis, gains, folder, GAIT, TINY)
    return snake, basis, gains, folder, state


@pytest.mark.slow
def test_training_keeps_the_covariance_fixed_and_exports_a_player(trained, tmp_path):
    snake, basis, gains, folder, state = trained
    model = state["best_model"]
    assert np.allclose(model.policy.log_std.detach().numpy(), -1.0)  # fixed diagonal covariance, never learned
    # each check in the step callback judged the model before its rollout's update; the last, after it
    assert [v["steps"] for v in state["validations"]] == [128, 256, 256]
    assert [v["trained_steps"] for v in state["validations"]] == [0, 128, 256]
    assert (folder / "best" / "model.zip").is_file() and (folder / "latest.json").is_file()
    path = export_gait_policy(tmp_path / "snake.pt", model, state["best_normalizer"], basis, gains,
                              {"character": "snake", "source_hash": snake.source_hash, "config": GAIT.__dict__})
    policy = load_gait_policy(path)
    assert np.array_equal(policy.basis, basis)
    # the NumPy player acts as SB3's deterministic policy does on the same normalised observations
    norm = state["best_normalizer"]
    rng = np.random.default_rng(0)
    for _ in range(5):
        obs = rng.normal(size=policy.obs_mean.shape).astype(np.float32)
        sb3, _ = model.predict(norm.normalize_obs(obs[None]), deterministic=True)
        assert np.allclose(policy.act(obs), np.clip(sb3[0], -1, 1), atol=1e-5)
    first, again = play_gait(snake, policy, 1.0), play_gait(snake, policy, 1.0)
    assert len(first.com) == 31
    assert np.array_equal(first.link_positions, again.link_positions)  # deterministic replay
    assert np.array_equal(policy_from_model(model, norm, basis, gains, {}).act(obs), policy.act(obs))


@pytest.mark.slow
def test_training_resumes_from_its_checkpoint(trained):
    snake, basis, gains, folder, state = trained
    more = train_gait(snake, basis, gains, folder, GAIT, GaitTrainConfig(**{**TINY.__dict__, "steps": 384}),
                      resume=True)
    assert more["steps"] == 384
    assert [v["steps"] for v in more["validations"]] == [128, 256, 256, 384, 384]
    assert [v["trained_steps"] for v in more["validations"]] == [0, 128, 256, 256, 384]
    with pytest.raises(GaitTrainingError, match="another character file or gait"):
        train_gait(snake, basis, gains, folder, GaitConfig(speed=2.0), TINY, resume=True)


class Interrupted(Exception):
    """Stands for a killed `coactive walk` or a cancelled gait job."""


@pytest.mark.slow
def test_an_interrupted_walk_takes_its_training_up_from_the_last_checkpoint(tmp_path, monkeypatch):
    monkeypatch.setenv("COACTIVE_HOME", str(tmp_path / "home"))
    settings = {"selection": Selection("top", k=2), "seconds": 1.0, "train": TINY, "babble": BabbleConfig(episodes=8),
                "episode_seconds": 1.0, "axial_friction": 0.2}

    def killed_after_the_first_checkpoint(stage, done, total):
        if stage == "train" and done > TINY.checkpoint_every:
            raise Interrupted

    with pytest.raises(Interrupted):
        walk("snake", 0.5, tmp_path / "a.usda", progress=killed_after_the_first_checkpoint, **settings)
    assert not (tmp_path / "a.usda").exists()
    (folder,) = (tmp_path / "home" / "gaits").glob("snake-*")
    snake = characters.load("snake")
    gait = gait_settings(snake, 0.5, episode_seconds=1.0, axial_friction=0.2)
    assert resumable_steps(folder / "training", snake, gait, TINY) == TINY.checkpoint_every
    other = GaitTrainConfig(**{**TINY.__dict__, "learning_rate": 0.05})
    assert resumable_steps(folder / "training", snake, gait, other) is None  # other PPO settings start afresh
    report = walk("snake", 0.5, tmp_path / "b.usda", **settings)
    assert report.policy["origin"] == "trained" and report.policy["resumed_from"] == TINY.checkpoint_every
    assert report.policy["steps"] == TINY.steps and report.measures["seconds"] == pytest.approx(1.0)
    assert [v["steps"] for v in report.policy["validation"]][0] == TINY.checkpoint_every  # kept from the first try
    fresh = walk("snake", 0.5, tmp_path / "c.usda", retrain=True, **settings)
    assert "resumed_from" not in fresh.policy and fresh.policy["steps"] == TINY.steps


def test_a_file_that_is_no_gait_policy_is_refused(tmp_path):
    bad = tmp_path / "x.pt"
    bad.write_bytes(b"not torch")
    with pytest.raises(GaitError, match="not a gait policy"):
        load_gait_policy(bad)
    with pytest.raises(GaitError, match="no gait policy"):
        load_gait_policy(tmp_path / "missing.pt")


def own_settings(policy) -> dict:
    """The settings a committed gait's command gave beyond its character's: the feet that take turns, the rhythm
    and the blow-up speed (as `walk --alternate`, `--pattern` and `--max-joint-velocity` ask), the clock that feet
    and rhythm follow, and the speed reward's width where its command gave `--velocity-tolerance`."""
    c = policy.config
    return {"alternate": c.alternate, "alternation_weight": c.alternation_weight, "pattern": c.pattern,
            "pattern_phase": c.pattern_phase, "max_joint_velocity": c.max_joint_velocity,
            **({"velocity_tolerance": c.velocity_tolerance} if "--velocity-tolerance" in policy.meta["command"] else {}),
            **({"clock_hz": c.clock_hz} if c.alternate or c.pattern else {})}


@pytest.mark.parametrize("path", sorted(GAITS.glob("*.pt")), ids=lambda p: p.stem)
def test_every_committed_gait_matches_todays_settings_so_walk_reuses_it(path):
    """A change to a character's gait settings (`CHARACTER_GAITS`) must come with the gait retrained."""
    policy = load_gait_policy(path)
    ch = characters.load(policy.meta["character"])
    assert policy.meta["source_hash"] == ch.source_hash, f"{path.name} is of another {ch.name} file: retrain it"
    today = gait_settings(ch, policy.config.speed, **own_settings(policy))
    assert policy.config == today, f"{path.name} was trained with other settings than today's: retrain it"
    assert gait_key(ch, policy.basis, policy.gains, today) == policy.meta["key"]


@pytest.mark.parametrize("path", sorted(GAITS.glob("*.pt")), ids=lambda p: p.stem)
def test_every_committed_gaits_control_space_has_the_signs_a_fresh_babble_gives(path):
    """A fresh SVD puts every coactivation under `sign_convention`; a committed row of the other sign would give
    another key, and `walk` would train anew instead of playing the file."""
    policy = load_gait_policy(path)
    assert np.all(sign_convention(policy.basis) == 1), f"{path.name}: resign it (GaitPolicy.resigned)"


@pytest.mark.slow
def test_todays_babble_finds_every_committed_gait_by_its_own_settings():
    """What `walk` does with a committed gait's own command: babble (here, afresh), select its coactivations, key
    C(k) with its settings, and find the file. Before the coactivations' sign and the key's rounding stopped hanging
    on the SVD's last bits, none of the seven was found on this machine and each command trained anew."""
    coacts = {}
    for path in sorted(GAITS.glob("*.pt")):
        policy = load_gait_policy(path)
        ch = characters.load(policy.meta["character"])
        if ch.name not in coacts:
            coacts[ch.name], _ = prepared_coactivations(ch, BabbleConfig(**policy.meta["babble"]))
        selection = Selection(**policy.meta["selection"])
        basis, gains = control_space(ch, coacts[ch.name], selection)
        np.testing.assert_allclose(basis, policy.basis, atol=1e-9, err_msg=path.name)
        key = gait_key(ch, basis, gains, gait_settings(ch, policy.config.speed, **own_settings(policy)), selection)
        assert find_policy(ch, key) == (path, "committed"), path.name


def test_a_gait_on_flipped_coactivations_plays_the_same_to_the_last_bit():
    """`GaitPolicy.resigned`: flipping rows of C(k) with the actor's excitations, its last-action inputs and the
    rhythm's amplitudes leaves the targets, and so the played gait, unchanged."""
    run = load_gait_policy(GAITS / "kangaroo-0.5mps-run-c1-3-9-11-12-13-15.pt")  # the one with a rhythm
    ch = characters.load("kangaroo")
    signs = np.array([1, -1, -1, 1, -1, 1, -1.0])
    flipped = run.resigned(signs)
    np.testing.assert_array_equal(flipped.basis, run.basis * signs[:, None])
    assert flipped.config.pattern == tuple(a * s + 0.0 for a, s in zip(run.config.pattern, signs))
    a, b = play_gait(ch, run, 1.0), play_gait(ch, flipped, 1.0)
    np.testing.assert_array_equal(a.link_positions, b.link_positions)
    np.testing.assert_array_equal(a.actions * signs, b.actions)
    with pytest.raises(GaitError, match="one sign"):
        run.resigned([1, -1])


def test_a_runs_footfalls_pattern_and_blow_up_speed_are_part_of_its_gaits_key_and_a_gait_without_them_keeps_its_key():
    ch = characters.load("kangaroo")
    basis, gains = np.eye(ch.dof_count)[:2], np.ones(2)
    hop = gait_settings(ch, 0.5)
    run = gait_settings(ch, 0.5, alternate=("left_heel", "right_heel"), alternation_weight=0.4)
    heavier = gait_settings(ch, 0.5, alternate=("left_heel", "right_heel"), alternation_weight=1.0)
    paced = gait_settings(ch, 0.5, alternate=("left_heel", "right_heel"), alternation_weight=0.4, pattern=(0.0, -0.3))
    phased = gait_settings(ch, 0.5, alternate=("left_heel", "right_heel"), alternation_weight=0.4, pattern=(0.0, -0.3),
                           pattern_phase=(0.0, 0.75))
    lenient = gait_settings(ch, 0.5, max_joint_velocity=200.0)
    keys = {gait_key(ch, basis, gains, g) for g in (hop, run, heavier, paced, phased, lenient)}
    assert len(keys) == 6
    # the settings a key leaves out at their defaults are those a gait committed before them lacks
    before = {k: v for k, v in asdict(hop).items()
              if k not in ("alternate", "alternation_weight", "pattern", "pattern_phase", "max_joint_velocity")}
    assert gait_key(ch, basis, gains, hop) == store.key(ch.source_hash, basis.tolist(), gains.tolist(), before)


def test_a_characters_own_ppo_settings_apply_and_a_short_budget_keeps_its_checkpoints():
    """The kangaroo's gaits train with their own PPO settings (CHARACTER_TRAINING); other bodies with the budget's."""
    kangaroo, snake = characters.load("kangaroo"), characters.load("snake")
    long = character_training(kangaroo, train_budget(400_000))
    assert (long.gamma, long.learning_rate, long.judge_seconds, long.checkpoint_every) == (0.99, 3e-4, 20.0, 50_000)
    assert long.steps == 400_000 and long.n_steps == train_budget(400_000).n_steps
    short = character_training(kangaroo, train_budget(128))
    assert short.checkpoint_every == train_budget(128).checkpoint_every and short.gamma == 0.99
    assert character_training(snake, train_budget(400_000)) == train_budget(400_000)


def test_the_cheetahs_own_blow_up_rule_finds_its_committed_gait_without_a_flag():
    """`coactive walk cheetah --speed 1 --top 8` plays the committed shuffle: its 200 rad/s rule is the cheetah's own
    (`CHARACTER_GAITS`), while another body keeps babble's 80 and the keys it was committed under."""
    policy = load_gait_policy(GAITS / "cheetah-1mps-top8.pt")
    ch = characters.load("cheetah")
    today = gait_settings(ch, 1.0)
    assert today.max_joint_velocity == 200.0 and gait_settings(characters.load("snake"), 1.0).max_joint_velocity == 80.0
    assert gait_key(ch, policy.basis, policy.gains, today) == policy.meta["key"]
