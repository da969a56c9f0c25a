"""Moves in the coactivation basis (issue 29): sinusoids on the excitations of a body's top
coactivations, explored by Algorithm 1 in a real pybullet world. They lie in the span of the body's own
babble and barely in the span of a body babbled along another axis; the basis is an option of the
vocabulary that leaves the per-DOF vocabularies' cache folders (and the policies keyed on them) alone.
A bold vocabulary in the basis draws its bold moves in it; moves along the babble's coordinations in the
per-DOF bold space (`MoveSpace.coordinated`) are drawn only where the space asks for them."""

from dataclasses import replace

import numpy as np
import pytest

from service.body.character import load
from service.cli import main
from service.dance.coactivation_cache import prepared_coactivations
from service.dance.energy import bold_vocabulary, play
from service.dance.preparation import DanceOptions, artifact_folder, check_basis
from service.dance.vocabulary import vocabulary_of
from service.motion.babble import BabbleConfig
from service.motion.coactivation import span_share
from service.motion.moves import (
    MOVE_SPACES,
    ExplorationConfig,
    basis_move,
    coordinated_move,
    exploration_space,
    in_calm_space,
    move_pose,
    propose_move,
    random_exploration,
    random_move,
    space_limits,
    vary_basis_move,
)

K = 4
BABBLE = BabbleConfig(episodes=12, seed=0)  # enough babble for the two bodies' coactivations to differ


@pytest.fixture(scope="module")
def bodies():
    return {name: (load(name), prepared_coactivations(load(name), BABBLE)[0]) for name in ("snake", "caterpillar")}


def poses_of(moves):
    return np.concatenate([move_pose(m, np.linspace(0, 2 * np.pi, 48, endpoint=False)) for m in moves])


def test_span_share_of_known_motions():
    basis = np.array([[1.0, 1.0, 0.0]])
    t = np.sin(np.linspace(0, 2 * np.pi, 50))[:, None]
    assert span_share(t * [2.0, 2.0, 0.0], basis) == pytest.approx(1.0)
    assert span_share(t * [1.0, -1.0, 0.0], basis) == pytest.approx(0.0, abs=1e-12)
    assert span_share(t * [1.0, 0.0, 0.0], basis) == pytest.approx(0.5)
    with pytest.raises(ValueError, match="does not move"):
        span_share(np.ones((10, 3)), basis)


def test_a_basis_move_lies_in_the_span_within_the_limits_and_repeats_with_its_seed(bodies):
    ch, coacts = bodies["snake"]
    basis, config = coacts.matrix(K), ExplorationConfig(basis="coactivation", coactivations=K)
    limit = space_limits(ch, exploration_space(config))
    moves = [basis_move(ch, basis, np.random.default_rng(s), config) for s in range(20)]
    for move in moves:
        assert np.all(np.abs(move[:, 0]) <= limit + 1e-9)
        assert set(np.unique(move[move[:, 0] != 0, 1])) == {1.0}
        assert np.abs(move[:, 0]).max() >= 0.3 * limit[np.abs(move[:, 0]).argmax()] - 1e-9
    assert span_share(poses_of(moves), basis) > 0.97  # DOFs under 2% of their limit are left still
    variants = [vary_basis_move(ch, moves[0], basis, np.random.default_rng(s), config) for s in range(10)]
    assert span_share(poses_of(variants), basis) > 0.9  # a mirror image may leave the span a little
    again = basis_move(ch, basis, np.random.default_rng(3), config)
    assert np.array_equal(again, moves[3])


def test_explored_basis_moves_are_the_bodys_own_style(bodies):
    (snake, snake_c), (_, cat_c) = bodies["snake"], bodies["caterpillar"]
    config = ExplorationConfig(count=3, seed=0, basis="coactivation", coactivations=K)
    found = random_exploration(snake, config, basis=snake_c.matrix(K))
    assert len(found.moves) == 3 and all(t.valid for t in found.trajectories)
    own, other = span_share(poses_of(found.moves), snake_c.matrix(K)), span_share(poses_of(found.moves), cat_c.matrix(K))
    assert own > 0.95 and other < 0.5 * own
    per_dof = random_exploration(snake, ExplorationConfig(count=3, seed=0))
    assert span_share(poses_of(per_dof.moves), snake_c.matrix(K)) < own


def test_a_coordinated_bold_move_lies_along_the_babble_past_the_calm_space_and_moves_the_snake_further(bodies):
    ch, coacts = bodies["snake"]
    basis, config = coacts.matrix(K), ExplorationConfig(space="bold")
    limit = space_limits(ch, MOVE_SPACES["bold"])
    rng = np.random.default_rng(0)
    moves = [coordinated_move(ch, basis, rng, config) for _ in range(20)]
    for move in moves:
        assert np.all(np.abs(move[:, 0]) <= limit + 1e-9) and not in_calm_space(ch, move)
        excitation, *_ = np.linalg.lstsq(basis.T, move[:, 0], rcond=None)
        assert np.linalg.norm(excitation @ basis - move[:, 0]) < 0.05 * np.linalg.norm(move[:, 0])
    assert any(np.all(m[m[:, 0] != 0, 1] == 0.5) for m in moves)  # the space's half time, too
    # in the real world: the chain bent along its own coordinations moves; random joints' bends cancel
    full_time = [m for m in moves if np.all(m[m[:, 0] != 0, 1] == 1.0)][:3]
    per_dof = [random_move(ch, np.random.default_rng(s), config) for s in range(3)]
    along = np.median([play(ch, m, 120.0).excursion for m in full_time])
    apart = np.median([play(ch, m, 120.0).excursion for m in per_dof])
    assert along > 2 * apart


def test_only_a_space_with_coordinated_draws_uses_the_coordinations(bodies, monkeypatch):
    ch, coacts = bodies["snake"]
    basis = coacts.matrix(K)
    monkeypatch.setitem(MOVE_SPACES, "bold", replace(MOVE_SPACES["bold"], coordinated=0.5))
    for space in ("calm", "bold"):
        config = ExplorationConfig(space=space)
        without = [propose_move(ch, [], np.random.default_rng(s), config) for s in range(12)]
        given = [propose_move(ch, [], np.random.default_rng(s), config, coordination=basis) for s in range(12)]
        same = sum(np.array_equal(a, b) for a, b in zip(without, given))
        assert same == 12 if space == "calm" else same < 12  # a calm exploration draws as it always did


def test_a_bold_vocabulary_in_the_coactivation_basis_draws_its_bold_moves_in_it(bodies):
    snake, coacts = bodies["snake"]
    basis = coacts.matrix(K)
    config = ExplorationConfig(count=1, seed=0, basis="coactivation", coactivations=K)
    calm_found = random_exploration(snake, config, basis=basis)
    calm = vocabulary_of(snake, calm_found.moves, calm_found.trajectories, calm_found.attempts)
    vocab = bold_vocabulary(snake, calm, config, judge=(None, None), coactivations=basis)
    bold = [m for m in vocab.moves if not any(np.array_equal(m, c) for c in calm.moves)]
    assert bold
    assert span_share(poses_of(bold), basis) > 0.97  # where per-DOF bold moves would leave the span


def test_a_changed_bold_space_explores_its_vocabulary_anew(salamander, monkeypatch):
    bold = DanceOptions(exploration=ExplorationConfig(space="bold"))
    before, calm = artifact_folder(salamander, bold), artifact_folder(salamander, DanceOptions())
    monkeypatch.setitem(MOVE_SPACES, "bold", replace(MOVE_SPACES["bold"], coordinated=0.5))
    assert artifact_folder(salamander, bold) != before
    assert artifact_folder(salamander, DanceOptions()) == calm  # the calm vocabularies (and policies) keep theirs


def test_the_basis_keys_only_the_vocabularies_that_use_it(salamander):
    default = artifact_folder(salamander, DanceOptions())
    joint = DanceOptions(exploration=ExplorationConfig(basis="joint", coactivations=7))
    assert artifact_folder(salamander, joint) == default
    basis = DanceOptions(exploration=ExplorationConfig(basis="coactivation"))
    assert artifact_folder(salamander, basis) != default
    with pytest.raises(ValueError, match="unknown move basis 'pca'"):
        check_basis(ExplorationConfig(basis="pca"), salamander.dof_count)
    with pytest.raises(ValueError, match=f"1 to {salamander.dof_count} coactivations"):
        check_basis(ExplorationConfig(basis="coactivation", coactivations=0), salamander.dof_count)


def test_dance_refuses_a_basis_the_body_cannot_give_before_any_work(tmp_path, capsys):
    out = tmp_path / "d.usda"
    code = main(["dance", str(tmp_path / "no-song.wav"), "-c", "snake", "-o", str(out), "--basis", "coactivation",
                 "--basis-coactivations", "999", "-q"])
    assert code != 0
    err = capsys.readouterr().err
    assert "coactivation basis takes 1 to" in err and "999" in err
    assert not out.exists()
