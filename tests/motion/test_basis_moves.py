"""Moves in the coactivation basis (issue 29): sinusoids on the excitations of a body's top
coactivations, explored by Algorithm 1 in a real pybullet world. They lie in the span of the body's own
babble and barely in the span of a body babbled along another axis; the basis is an option of the
vocabulary that leaves the per-DOF vocabularies' cache folders (and the policies keyed on them) alone."""

import numpy as np
import pytest

from service.body.character import load
from service.cli import main
from service.dance.coactivation_cache import prepared_coactivations
from service.dance.preparation import DanceOptions, artifact_folder, check_basis
from service.motion.babble import BabbleConfig
from service.motion.coactivation import span_share
from service.motion.moves import (
    ExplorationConfig,
    basis_move,
    exploration_space,
    move_pose,
    random_exploration,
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
