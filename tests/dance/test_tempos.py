"""Tempo checks: a move that stands at exploration's 120 BPM but topples the body at a song's slower tempo."""

import json

import numpy as np
import pytest

from service.body.character import load
from service.body.physics import World
from service.dance import tempos
from service.dance.tempos import TEMPOS_FILE, bracket, playable, stored_validity, tempo_validity
from service.motion.moves import ValidityConfig, simulate_move

# a move of the snake's default calm vocabulary (its 19th): DOF -> amplitude, each at the base frequency.
# At 120 BPM it stands; at 80 BPM it flips the snake, as songs at 80 and 95 BPM showed.
SNAKE_FLIPPER = {2: -0.801, 5: -0.2827, 10: 0.0381, 14: -0.1407, 15: -0.1103, 16: -0.5875, 18: 0.1068,
                 20: -0.6479, 23: 0.6759}


@pytest.fixture(scope="module")
def snake_moves():
    snake = load("snake")
    flipper = np.zeros((snake.dof_count, 2))
    for dof, amp in SNAKE_FLIPPER.items():
        flipper[dof] = (amp, 1.0)
    calm = flipper.copy()
    calm[:, 0] *= 0.3
    return snake, np.stack([flipper, calm])


def test_bracket_takes_the_checked_tempos_either_side_or_the_nearest_end():
    assert bracket(95.0) == (80.0, 100.0)
    assert bracket(120.0) == (120.0,)
    assert bracket(131.0) == (120.0, 140.0)
    assert bracket(60.0) == (80.0,) and bracket(190.0) == (160.0,)


def test_a_move_that_stands_at_120_bpm_and_flips_the_snake_at_80_is_left_out_of_slow_songs(snake_moves, tmp_path,
                                                                                          monkeypatch):
    snake, moves = snake_moves
    with World(snake) as world:
        assert simulate_move(world, moves[0], ValidityConfig()).valid  # exploration's oracle passes it
    checks = tempo_validity(snake, moves, (80.0, 160.0), tmp_path, workers=2)
    assert checks[80.0].tolist() == [False, True]
    assert checks[160.0].tolist() == [True, True]
    assert checks[120.0].tolist() == [True, True]  # exploration's own tempo, which every move passed
    assert playable(checks, 85.0).tolist() == [False, True]
    assert playable(checks, 150.0).tolist() == [True, True]
    assert playable(checks, 85.0, holders=["policy", "clock"]).tolist() == [True, True]  # judged by the policy
    # kept in the folder: asked again, nothing is simulated
    saved = json.loads((tmp_path / TEMPOS_FILE).read_text())
    assert saved["tempos"]["80"] == [False, True]
    monkeypatch.setattr(tempos, "_check_moves", lambda job: pytest.fail("checked a tempo already kept"))
    again = tempo_validity(snake, moves, (80.0, 160.0), tmp_path)
    assert again[80.0].tolist() == [False, True]
    # a record of other moves is not theirs: only the reference tempo is known
    assert set(stored_validity(tmp_path, moves[::-1])) == {120.0}
    # one worker or two, the same checks
    monkeypatch.undo()
    assert tempo_validity(snake, moves, (80.0,), None, workers=1)[80.0].tolist() == [False, True]
