"""The move-discovery GAN (seed Algorithm 2) against the real physics oracle, with tiny budgets."""

import numpy as np
import pytest
import torch

from service.body.character import load
from service.body.physics import World
from service.executor import LocalExecutor
from service.learning.discovery import discover_moves
from service.learning.gan import (
    GanConfig,
    Generator,
    agreement,
    encode_generated,
    encode_moves,
    gan_discovery,
    load_checkpoint,
    new_state,
    propose,
    refresh,
    to_moves,
)
from service.learning.search import InProcess, search, uniform_moves
from service.motion.moves import amplitude_limits, is_unique, is_valid_move

TINY = GanConfig(batch=4, seed_validations=8, updates=4, seed=5)


@pytest.fixture(scope="module")
def discovered(salamander, tmp_path_factory):
    path = tmp_path_factory.mktemp("gan") / "gan.pt"
    state = gan_discovery(salamander, count=6, budget=20, executor=InProcess(), config=TINY, checkpoint=path)
    return state, path


@pytest.mark.parametrize("name", ["salamander", "cheetah"])
def test_generator_moves_stay_inside_the_limits_with_muted_dofs(name):
    ch = load(name)
    limits = amplitude_limits(ch)
    torch.manual_seed(0)
    g = Generator(limits, noise=8, hidden=32)
    with torch.no_grad():
        for p in g.parameters():
            p.mul_(20.0)  # saturate tanh and sigmoid: the scaling alone must keep moves legal
        out = g(torch.randn(64, 8) * 5)
    moves = to_moves(out)
    amps = np.array([m[:, 0] for m in moves])
    freqs = np.array([m[:, 1] for m in moves])
    assert np.all(np.abs(amps) <= limits + 1e-6)
    assert np.all(amps[:, limits <= 1e-3] == 0)
    assert set(np.unique(freqs)) <= {0.0, 1.0}
    assert (freqs == 0).any(), "some DOFs must be muted"
    assert (freqs > 0).any(axis=1).all(), "every move plays at least one DOF"
    assert np.all(amps[freqs == 0] == 0)


def test_gan_moves_are_valid_and_unique(salamander, discovered):
    state, _ = discovered
    found = state.corpora.valid
    assert 1 <= len(found) <= 6 and state.corpora.validations <= 20
    assert state.step > 0, "the generator must have proposed moves after the seeded corpora"
    for i, move in enumerate(found):
        assert is_unique(move, found[:i] + found[i + 1:])
    with World(salamander) as w:
        assert all(is_valid_move(w, m) for m in found)
    assert state.corpora.invalid, "the invalid corpus V- is filled by the oracle too"


def test_same_seed_same_moves_on_one_or_two_workers(salamander, discovered):
    state, _ = discovered
    ex = LocalExecutor(2)
    try:
        again = gan_discovery(salamander, count=6, budget=20, executor=ex, config=TINY)
    finally:
        ex.shutdown()
    assert again.corpora.validations == state.corpora.validations
    np.testing.assert_array_equal(np.array(again.corpora.valid), np.array(state.corpora.valid))
    np.testing.assert_array_equal(np.array(again.corpora.invalid), np.array(state.corpora.invalid))
    other = gan_discovery(salamander, count=2, budget=8, executor=InProcess(), config=GanConfig(seed=6, batch=4,
                                                                                                seed_validations=8))
    assert not np.array_equal(np.array(other.corpora.valid[:1]), np.array(state.corpora.valid[:1]))


def test_checkpoint_reloads_networks_and_corpora(salamander, discovered):
    state, path = discovered
    back = load_checkpoint(path, salamander)
    assert back.step == state.step and back.config == state.config
    z = torch.randn(5, TINY.noise, generator=torch.Generator().manual_seed(1))
    with torch.no_grad():
        torch.testing.assert_close(back.generator(z), state.generator(z))
        x = torch.rand(5, 2 * salamander.dof_count)
        torch.testing.assert_close(back.discriminator(x), state.discriminator(x))
    np.testing.assert_array_equal(np.array(back.corpora.valid), np.array(state.corpora.valid))
    assert back.corpora.validations == state.corpora.validations
    with pytest.raises(ValueError, match="checkpoint of 'salamander'"):
        load_checkpoint(path, load("snake"))


def test_refresh_deduplicates_and_crops_the_invalid_corpus(salamander):
    state = new_state(salamander, GanConfig(invalid_limit=3))
    base = uniform_moves(salamander, 5, np.random.default_rng(0))
    near = base[0].copy()
    near[near[:, 1] > 0, 0] += 0.01
    state.corpora.invalid = base + [near]
    refresh(state)
    assert len(state.corpora.invalid) == 3
    np.testing.assert_array_equal(state.corpora.invalid[-1], base[-1])


def test_discriminator_learns_the_oracles_labels(salamander, discovered):
    """On the corpora the oracle labelled, the trained discriminator ranks valid moves above invalid ones
    better than chance (AUC 0.5) and better than before training.

    On held-out moves it does not at these budgets (bench_discovery measures it), so this
    checks the training does what Algorithm 2 asks of it, not that validity generalises.
    """
    state, _ = discovered
    c = state.corpora
    fresh = new_state(salamander, state.config).discriminator
    labels = [True] * len(c.valid) + [False] * len(c.invalid)
    trained = agreement(state.discriminator, salamander, c.valid + c.invalid, labels)
    untrained = agreement(fresh, salamander, c.valid + c.invalid, labels)
    assert trained["auc"] > 0.6 and trained["auc"] > untrained["auc"], (trained, untrained)


def test_agreement_has_no_ranking_when_every_move_has_one_label(salamander):
    """With only valid (or only invalid) moves there is no pair to rank: the AUC is nan, not chance's 0.5,
    while accuracy still counts the moves the discriminator labels right."""
    d = new_state(salamander, GanConfig()).discriminator
    moves = uniform_moves(salamander, 6, np.random.default_rng(0))
    for label in (True, False):
        score = agreement(d, salamander, moves, [label] * 6)
        assert np.isnan(score["auc"]) and score["valid_share"] == float(label)
        assert 0 <= score["agreement"] == score["balanced"] <= 1
    mixed = agreement(d, salamander, moves, [True, False] * 3)
    assert 0 <= mixed["auc"] <= 1


def test_screening_sends_the_discriminators_likeliest_valid_candidates_to_the_oracle(salamander, discovered):
    """With `screen` = 4 the generator draws four candidates per proposed move and the
    discriminator's top-ranked unique ones are proposed: they outrank the draw they came from."""
    state, _ = discovered
    assert state.config.screen == 4
    noise = state.noise.get_state()
    proposed = propose(state, state.config.batch)
    state.noise.set_state(noise)
    limits = amplitude_limits(salamander)
    with torch.no_grad():
        drawn = state.generator(torch.randn(state.config.batch * 4, state.config.noise, generator=state.noise))
        logits = state.discriminator(encode_generated(drawn, state.generator.limits)).numpy()
        chosen = state.discriminator(encode_moves(proposed, limits)).numpy()
    assert len(proposed) == state.config.batch
    assert chosen.mean() > logits.mean() + 0.1 * logits.std()
    assert chosen.min() >= np.sort(logits)[len(logits) // 2] - 1e-5, "every proposal from the better half"


def test_discover_moves_checks_its_input(salamander):
    from service.learning.discovery import DiscoveryError

    with pytest.raises(DiscoveryError, match="unknown discovery method 'annealing'"):
        discover_moves(salamander, method="annealing", count=2)
    with pytest.raises(DiscoveryError, match="at least 1"):
        discover_moves(salamander, method="random", count=0)


def test_ray_validates_like_local_processes(salamander):
    """The same search on a local Ray session (ray.init) finds the same moves as in this process."""
    from service.executor import make_executor

    ex = make_executor(2, ray="local")
    try:
        on_ray = search(salamander, "random", 3, 4, 11, ex)
    finally:
        ex.shutdown()
    here = search(salamander, "random", 3, 4, 11, InProcess())
    assert on_ray.validations == here.validations == 4
    np.testing.assert_array_equal(np.array(on_ray.valid), np.array(here.valid))
