"""Energy tiers: the bold move space, moves judged by the controller that dances them, and the vocabulary an
energy allows (real pybullet where a body moves)."""

import numpy as np
import pytest

from service.body.character import load
from service.cli import main
from service.dance import preparation
from service.dance.choreography import choreograph
from service.dance.energy import (
    HOLD_BEAT_SHIFT,
    HOLD_MIN_BEAT,
    HOLD_MIN_UP,
    EnergyError,
    best_lead_alignment,
    bold_practice,
    check_energy,
    combine,
    energy_practice,
    energy_tiers,
    energy_vocabulary,
    judge_move,
    play,
    practice_score,
    retier,
)
from service.dance.vocabulary import Vocabulary, VocabularyError, vocabulary_of
from service.motion.move_graph import MoveFeatures, build_move_graph
from service.motion.moves import (
    MOVE_SPACES,
    ExplorationConfig,
    active_dofs,
    couple,
    in_calm_space,
    mirror_move,
    random_move,
    space_limits,
)
from service.pipeline import DanceError, limit_energy, perform_dance


def test_a_half_time_dof_is_at_an_extreme_every_other_beat_and_full_time_ones_every_beat():
    move = np.array([[0.4, 1.0], [0.3, 0.5], [0.0, 0.0]])
    half = np.array([[0.4, 0.5], [0.3, 0.5], [0.0, 0.0]])
    score = practice_score(move, 120.0)
    beats = score.beats[4:8]
    poses = score.targets(beats, led=False)
    np.testing.assert_allclose(np.abs(poses[:, 0]), 0.4, atol=1e-9)  # every beat
    np.testing.assert_allclose(np.abs(poses[[0, 2], 1]), 0.3, atol=1e-9)  # every other beat
    np.testing.assert_allclose(poses[[1, 3], 1], 0.0, atol=1e-9)
    assert poses[0, 1] == pytest.approx(-poses[2, 1])
    # a move whose DOFs all play at 1/2 is half time, not the full-time move played at the beat's rate
    p = practice_score(half, 120.0).targets(beats, led=False)
    np.testing.assert_allclose(p[[1, 3]], 0.0, atol=1e-9)
    np.testing.assert_allclose(np.abs(p[[0, 2], 0]), 0.4, atol=1e-9)


def test_the_bold_space_reaches_the_larger_side_and_couples_mirror_partners(salamander):
    cheetah = load("cheetah")  # knees bend one way: the larger side is far past the smaller one
    calm, bold = space_limits(cheetah, MOVE_SPACES["calm"]), space_limits(cheetah, MOVE_SPACES["bold"])
    assert np.all(bold >= calm) and np.any(bold > 10 * calm)
    rng = np.random.default_rng(0)
    moves = [random_move(salamander, rng, ExplorationConfig(space="bold")) for _ in range(60)]
    assert any(not in_calm_space(salamander, m) for m in moves)
    assert any(np.all(m[active_dofs(m), 1] == 0.5) for m in moves)
    calm_moves = [random_move(salamander, rng, ExplorationConfig()) for _ in range(20)]
    assert all(in_calm_space(salamander, m) for m in calm_moves)
    one = calm_moves[0]
    np.testing.assert_allclose(couple(salamander, one, in_phase=True), mirror_move(salamander, couple(salamander, one, True)))
    anti = couple(salamander, one, in_phase=False)
    np.testing.assert_allclose(mirror_move(salamander, anti)[active_dofs(anti), 0], -anti[active_dofs(anti), 0])


def test_a_bold_move_moves_the_body_further_than_its_calm_version():
    cheetah = load("cheetah")  # its knees bend one way: the calm space moves them a hair, the bold one far
    knees = [i for i, n in enumerate(cheetah.dof_names) if "knee" in n]
    calm = np.zeros((cheetah.dof_count, 2))
    bold = calm.copy()
    for i in knees:
        big = cheetah.upper[i] if abs(cheetah.upper[i]) > abs(cheetah.lower[i]) else cheetah.lower[i]
        calm[i] = (np.sign(big) * space_limits(cheetah, MOVE_SPACES["calm"])[i], 1.0)
        bold[i] = (0.5 * big, 1.0)
    assert in_calm_space(cheetah, calm) and not in_calm_space(cheetah, bold)
    a, b = play(cheetah, calm, 120.0), play(cheetah, bold, 120.0)
    assert a.valid and b.valid and b.holder == "clock"
    assert b.excursion > 2 * a.excursion > 0


def test_beat_alignment_forgives_a_constant_lead_within_the_shift_and_no_more():
    beats = 0.5 * np.arange(1, 9)
    assert best_lead_alignment(beats, beats + 0.8 * HOLD_BEAT_SHIFT) == pytest.approx(1.0)
    assert best_lead_alignment(beats, beats - 0.8 * HOLD_BEAT_SHIFT) == pytest.approx(1.0)
    assert best_lead_alignment(beats, beats + 0.25) < 0.1  # half a beat off: on the off-beat
    assert best_lead_alignment(beats, beats[::2]) == pytest.approx(0.5)  # half time marks every other beat


def test_the_judge_refuses_a_move_off_the_beat_and_says_at_which_tempo(salamander, salamander_moves):
    """A calm move the clock holds: its judged count's own alignment decides."""
    move = salamander_moves.moves[0]
    held = judge_move(salamander, move, tempos=(120.0,), min_beat=0.0)
    assert held.valid and held.holder == "clock" and 0.0 < held.beat_alignment <= 1.0
    assert judge_move(salamander, move, tempos=(120.0,), min_beat=held.beat_alignment).valid
    refused = judge_move(salamander, move, tempos=(120.0,), min_beat=held.beat_alignment + 0.01)
    assert not refused.valid and "off the beat" in refused.reason and "120 BPM" in refused.reason
    assert 0.0 < HOLD_MIN_BEAT < 1.0


def test_a_move_that_topples_the_body_is_held_by_no_controller(salamander):
    wild = np.zeros((salamander.dof_count, 2))
    wild[:, 0] = space_limits(salamander, MOVE_SPACES["bold"])
    wild[:, 1] = 0.5
    judged = judge_move(salamander, wild, tempos=(160.0,))
    assert not judged.valid and "BPM" in judged.reason


def test_the_judge_refuses_a_move_that_tips_the_body_near_rolling_over_though_a_dance_would_call_it_up():
    """The snake's head and tail raised while its front sweeps sideways: up by a dance's fall line (0.3 of world z),
    but under the judge's margin, so no bold vocabulary takes it; a cached one judged by another rule is not reused."""
    snake = load("snake")
    move = np.zeros((snake.dof_count, 2))
    move[:, 1] = 1.0
    for name, amplitude in {"joint_1.yaw": -0.9, "joint_1.pitch": -0.95, "joint_2.yaw": -1.1, "joint_6.pitch": -0.8,
                            "joint_7.yaw": -0.8, "joint_7.pitch": 0.65, "joint_8.pitch": 0.7}.items():
        move[snake.dof_names.index(name), 0] = amplitude
    assert HOLD_MIN_UP > 0.3
    danced = play(snake, move, 120.0, min_up=0.3)
    assert danced.valid and danced.holder == "clock"
    judged = judge_move(snake, move, tempos=(120.0,))
    assert not judged.valid and "margin" in judged.reason and "120 BPM" in judged.reason
    bold = preparation.DanceOptions(exploration=ExplorationConfig(space="bold"))
    here = preparation.artifact_folder(snake, bold)
    assert here != preparation.artifact_folder(snake, preparation.DanceOptions())
    other = dict(preparation.JUDGE_RULE, min_up=0.3)
    with pytest.MonkeyPatch.context() as mp:
        mp.setattr(preparation, "JUDGE_RULE", other)
        assert preparation.artifact_folder(snake, bold) != here


def test_tiers_follow_the_rule(salamander):
    limits = space_limits(salamander, MOVE_SPACES["calm"])
    calm = np.zeros((salamander.dof_count, 2))
    calm[0] = (0.5 * limits[0], 1.0)
    half = calm.copy()
    half[0, 1] = 0.5
    assert energy_tiers(salamander, [calm, calm, half, half], [0.01, 0.03, 0.021, 0.04]) == \
        ["calm", "calm", "lively", "bold"]
    # outside the calm space but moving the body less than the typical calm move (0.02): no livelier
    assert energy_tiers(salamander, [calm, calm, half], [0.01, 0.03, 0.015]) == ["calm", "calm", "calm"]


def _features(n: int, d: int) -> list[MoveFeatures]:
    rng = np.random.default_rng(0)
    return [MoveFeatures(rng.random(8), float(rng.random()), float(rng.random()), 0.0, "still", np.ones(d, bool))
            for _ in range(n)]


def _vocabulary(character, tiers, holders) -> Vocabulary:
    n, d = len(tiers), character.dof_count
    moves = np.zeros((n, d, 2))
    moves[:, 0] = (0.1, 1.0)
    features = _features(n, d)
    return Vocabulary(moves=moves, features=features, graph=build_move_graph(features), lag=0.05, attempts=n,
                      lags=np.full(n, 0.05), tiers=list(tiers), holders=list(holders), judged_with=None, space="bold")


def test_an_energy_keeps_its_tier_and_the_calmer_ones_and_the_clock_never_gets_a_policy_only_move(salamander):
    vocab = _vocabulary(salamander, ["calm", "lively", "bold", "bold", "calm"],
                        ["clock", "clock", "clock", "policy", "clock"])
    for energy, clock, kept in (("calm", True, [0, 4]), ("lively", True, [0, 1, 4]), ("bold", True, [0, 1, 2, 4]),
                                ("bold", False, [0, 1, 2, 3, 4])):
        cut, index = energy_vocabulary(vocab, energy, clock)
        assert list(index) == kept and len(cut) == len(kept) and cut.graph.n == len(kept)
        assert cut.tiers == [vocab.tiers[i] for i in kept]
        assert [f.tier for f in cut.features] == cut.tiers  # what the choreography sees of each move's tier
    cut, index = limit_energy(salamander, vocab, "key", "bold", controller="clock")
    assert "policy" not in cut.holders and 3 not in index
    with pytest.raises(EnergyError, match="choose one of calm, lively, bold"):
        check_energy("wild")
    # a calm vocabulary (no tiers) is calm throughout: every energy dances all of it
    calm = Vocabulary(vocab.moves, vocab.features, vocab.graph, 0.05, 5)
    assert len(energy_vocabulary(calm, "bold", True)[0]) == 5
    assert {f.tier for f in calm.features} == {"calm"}
    with pytest.raises(VocabularyError, match="5 moves but 2 tiers"):
        Vocabulary(vocab.moves, vocab.features, vocab.graph, 0.05, 5, tiers=["calm", "bold"])


def test_the_clock_is_never_asked_to_dance_a_policy_only_move(salamander, tmp_path):
    vocab = _vocabulary(salamander, ["calm", "bold"], ["clock", "policy"])
    beats = 0.5 * np.arange(1, 12)
    analysis = {"beats": beats.tolist(), "eight_counts": [[0.5, 2.5], [2.5, 4.5]], "count_beats": [[0, 4], [4, 8]],
                "duration": 5.0, "count_melody": [[0.0] * 8, [1.0] * 8], "count_segments": [0, 1]}
    with pytest.raises(DanceError, match="held only by the trained policy"):
        perform_dance(salamander, vocab, "key", analysis, [0, 1], "song.wav", tmp_path / "x.usda", controller="clock")
    assert not (tmp_path / "x.usda").exists()


def test_dance_refuses_an_unknown_energy_by_name(capsys):
    with pytest.raises(SystemExit) as e:
        main(["dance", "song.wav", "--energy", "wild"])
    assert e.value.code == 2
    assert "invalid choice: 'wild'" in capsys.readouterr().err


@pytest.mark.slow
def test_discovery_in_the_bold_space_judges_its_moves_by_the_controller_and_labels_them():
    from service.learning.discovery import discover_moves
    from service.learning.search import DiscoveryError

    with pytest.raises(DiscoveryError, match="unknown energy 'wild'"):
        discover_moves("snake", "random", count=1, energy="wild")
    vocab, spent = discover_moves("snake", "gan", count=1, seed=0, budget=3, energy="bold")
    assert vocab.space == "bold" and len(vocab.tiers) == len(vocab.holders) == len(vocab) >= 1
    assert vocab.tiers[0] == "calm" and set(vocab.holders) <= {"clock", "policy"} and spent >= 2
    assert all(x > 0 for x in vocab.excursions)


@pytest.mark.slow
def test_a_freshly_built_bold_vocabulary_choreographs_as_it_will_from_the_cache(salamander, salamander_moves,
                                                                               tmp_path):
    """Each move's features carry its tier as built, not only after a save and a load: the first dance of a new
    bold vocabulary once saw every move as calm in the energy term, and chose other moves than every dance after."""
    calm = vocabulary_of(salamander, salamander_moves.moves[:2], salamander_moves.trajectories[:2],
                         salamander_moves.attempts)
    wide = np.array(salamander_moves.moves[0], dtype=float)
    reach = space_limits(salamander, MOVE_SPACES["bold"])
    wide[:, 0] = np.sign(wide[:, 0]) * np.minimum(2.0 * np.abs(wide[:, 0]), reach)  # twice as far, in the bold space
    judged = judge_move(salamander, wide, None, calm.lag)
    assert judged.valid and not in_calm_space(salamander, wide)
    fresh = combine(salamander, calm, [wide], [judged], 1, (None, "none"))
    assert fresh.tiers[-1] != "calm"  # the case: a move the energy term favours on loud counts
    assert [f.tier for f in fresh.features] == fresh.tiers
    fresh.save(tmp_path)
    loaded = Vocabulary.load(tmp_path)
    melody = np.linspace(0.1, 1.0, 8)[:, None] * np.ones((8, 8))  # the song grows louder count by count
    segment = np.zeros(8, dtype=int)
    built = choreograph(melody, segment, fresh.features, fresh.graph).moves
    assert built == choreograph(melody, segment, loaded.features, loaded.graph).moves
    assert len(fresh) - 1 in built


def test_a_cached_vocabulary_is_cut_by_todays_tier_rule(salamander):
    """Tiers saved under an older rule (a small half-time move called lively) are taken again from the excursions."""
    vocab = _vocabulary(salamander, ["calm", "calm", "lively", "lively"], ["clock"] * 4)
    vocab.moves[2:, 0, 1] = 0.5  # half time: outside the calm space
    vocab.excursions = [0.02, 0.02, 0.01, 0.05]
    assert retier(salamander, vocab).tiers == ["calm", "calm", "calm", "bold"]
    cut, index = limit_energy(salamander, vocab, "key", "lively", controller="clock")
    assert list(index) == [0, 1, 2] and [f.tier for f in cut.features] == ["calm"] * 3
    assert retier(salamander, Vocabulary(vocab.moves, vocab.features, vocab.graph, 0.05, 4)).tiers is None


def test_an_energys_practice_is_what_a_policy_may_dance_of_it_ranked_calm_first(salamander):
    vocab = _vocabulary(salamander, ["calm", "bold", "lively", "bold", "calm"],
                        ["clock", "policy", "clock", "clock", "clock"])
    vocab.moves[:, 0, 0] = np.arange(5) / 10  # tell the moves apart
    vocab.lags = np.array([0.05, 0.05, 0.07, 0.02, 0.05])
    moves, ranks, leads = energy_practice(vocab, "bold")
    np.testing.assert_array_equal(moves, vocab.moves)  # a policy-only move is practised: a policy dances it
    assert list(ranks) == [0, 2, 1, 2, 0]
    np.testing.assert_allclose(leads, [0.0, 0.0, 0.02, -0.03, 0.0])
    moves, ranks, leads = energy_practice(vocab, "lively")
    np.testing.assert_array_equal(moves, vocab.moves[[0, 2, 4]])
    assert list(ranks) == [0, 1, 0]
    np.testing.assert_allclose(leads, [0.0, 0.02, 0.0])


def test_bold_practice_adds_bold_space_moves_ranked_by_what_the_clock_makes_of_them(salamander):
    calm = _vocabulary(salamander, ["calm"] * 2, ["clock"] * 2)
    moves, ranks, leads = bold_practice(salamander, calm, 3, seed=4)
    assert moves.shape == (5, salamander.dof_count, 2) and np.array_equal(moves[:2], calm.moves)
    assert list(ranks[:2]) == [0, 0] and set(ranks[2:]) <= {1, 2}
    for move, rank in zip(moves[2:], ranks[2:]):
        assert not in_calm_space(salamander, move)
        assert rank == (1 if judge_move(salamander, move, None, calm.lag).valid else 2)
    np.testing.assert_array_equal(leads, np.r_[calm.move_leads, np.zeros(3)])
    again, _, _ = bold_practice(salamander, calm, 3, seed=4)
    np.testing.assert_array_equal(again, moves)  # seeded
