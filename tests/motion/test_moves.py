import numpy as np

from service.body.physics import World
from service.motion.moves import (
    ExplorationConfig,
    ValidityConfig,
    active_dofs,
    amplitude_limits,
    is_unique,
    is_valid_move,
    mirror_move,
    move_pose,
    random_exploration,
    simulate_move,
)


def test_move_pose_is_a_sinusoid_per_dof():
    move = np.array([[0.5, 1.0], [0.2, 2.0], [0.3, 0.0]])
    np.testing.assert_allclose(move_pose(move, np.pi / 2), [0.5, 0.0, 0.0], atol=1e-12)
    np.testing.assert_allclose(move_pose(move, np.pi / 4), [0.5 * np.sin(np.pi / 4), 0.2, 0.0])
    assert move_pose(move, np.linspace(0, 1, 7)).shape == (7, 3)
    assert active_dofs(move).tolist() == [True, True, False]


def test_uniqueness_compares_active_sets_then_amplitudes():
    a = np.zeros((6, 2))
    a[1] = [0.5, 1]
    b = a.copy()
    b[1, 0] += 0.05
    c = a.copy()
    c[1, 0] += 0.5
    d = a.copy()
    d[2] = [0.5, 1]
    assert not is_unique(b, [a])
    assert is_unique(c, [a])
    assert is_unique(d, [a])
    assert is_unique(a, [])


def test_a_gentle_move_is_valid_and_a_violent_roll_is_not(salamander):
    gentle = np.zeros((48, 2))
    yaw = [salamander.dof_names.index(f"spine_{k}.yaw") for k in range(3, 9)]
    gentle[yaw] = [0.3, 1.0]
    roll = np.zeros((48, 2))
    rolls = [salamander.dof_names.index(f"spine_{k}.roll") for k in range(1, 13)]
    roll[rolls] = [amplitude_limits(salamander)[rolls[0]], 1.0]
    pitch = [salamander.dof_names.index(f"spine_{k}.pitch") for k in range(1, 4)]
    roll[pitch] = [-0.4, 1.0]
    with World(salamander) as w:
        assert is_valid_move(w, gentle)
        near = simulate_move(w, roll)
        fall = simulate_move(w, roll, ValidityConfig(clearance=0.0))
    assert not near.valid and near.reason == "forbidden link too close to the ground"
    assert not fall.valid and fall.reason in ("forbidden link on the ground", "root flipped")
    assert len(near.root_positions) <= len(fall.root_positions)  # the margin trips first


def test_a_move_that_flips_the_body_late_in_its_count_is_invalid():
    """A move plays for a whole eight-count (four periods); this kangaroo move was kept
    when validation ran two, and the kangaroo fell in practice dances with it."""
    from service.body.character import load

    kangaroo = load("kangaroo")
    move = np.zeros((kangaroo.dof_count, 2))
    for dof, amplitude in {2: 0.2773, 4: -0.1077, 7: 0.0096, 9: -0.0412, 11: -0.0012, 12: -0.0375, 14: 0.2027,
                           20: 0.0281, 23: -0.0068, 25: 0.0924}.items():
        move[dof] = [amplitude, 1.0]
    with World(kangaroo) as w:
        two = simulate_move(w, move, ValidityConfig(periods=2))
        whole = simulate_move(w, move)
    assert ValidityConfig().periods * ValidityConfig().period == 4.0
    assert two.valid
    assert not whole.valid and whole.reason == "root flipped"
    assert len(whole.root_positions) * whole.dt > 2.0  # it flips after the two periods the old check ran


def test_mirrored_move_swaps_limbs(salamander):
    move = np.zeros((48, 2))
    fl = salamander.dof_names.index("fl_limb.yaw")
    fr = salamander.dof_names.index("fr_limb.yaw")
    move[fl] = [0.7, 1.0]
    m = mirror_move(salamander, move)
    assert m[fr].tolist() == [-0.7, 1.0] and m[fl].tolist() == [0.0, 0.0]


def test_random_exploration_finds_valid_unique_moves_reproducibly(salamander, salamander_moves):
    found = salamander_moves
    assert len(found.moves) == 4 and found.attempts >= 4
    limit = amplitude_limits(salamander)
    for i, m in enumerate(found.moves):
        assert m.shape == (48, 2)
        assert np.all(np.abs(m[:, 0]) <= limit + 1e-12)
        assert set(np.unique(m[:, 1])) <= {0.0, 1.0, 2.0}
        assert is_unique(m, found.moves[:i])
        assert found.trajectories[i].valid
    again = random_exploration(salamander, ExplorationConfig(count=2, seed=3))
    np.testing.assert_array_equal(again.moves[0], found.moves[0])


def test_exploration_stops_after_max_tries(salamander):
    # an impossible drift limit makes every move invalid
    found = random_exploration(salamander, ExplorationConfig(count=3, max_tries=3, seed=0),
                               ValidityConfig(max_drift=1e-9))
    assert found.moves == [] and found.attempts == 3
    assert found.failures == {"drifted far from the start": 3}
