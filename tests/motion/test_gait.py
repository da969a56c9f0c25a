"""The gait's control space, reward and termination rules, on real pybullet bodies."""

import numpy as np
import pytest

from service.body import character as characters
from service.dance.coactivation_cache import prepared_coactivations
from service.motion.babble import BabbleConfig
from service.motion.gait import (
    GaitBody,
    GaitConfig,
    GaitError,
    GaitRun,
    Selection,
    control_space,
    excitations_to_targets,
    feet,
    parse_indices,
    select_rows,
    side_links,
    turn_shares,
)

BABBLE = BabbleConfig(episodes=8)


@pytest.fixture(scope="module")
def snake():
    return characters.load("snake")


@pytest.fixture(scope="module")
def snake_coacts(snake, tmp_path_factory):
    with pytest.MonkeyPatch.context() as mp:  # module-scoped: set up before the per-test store
        mp.setenv("COACTIVE_HOME", str(tmp_path_factory.mktemp("home")))
        return prepared_coactivations(snake, BABBLE)[0]


def test_targets_are_excitations_times_the_selected_coactivations(snake, snake_coacts):
    basis, gains = control_space(snake, snake_coacts, Selection("manual", indices=(1, 3)))
    assert np.array_equal(basis, snake_coacts.basis[[0, 2]])  # 1-based, as the gallery numbers them
    action = np.array([0.7, -0.4])
    u = excitations_to_targets(action, basis, gains, snake.lower, snake.upper)
    expected = np.clip((action * gains) @ snake_coacts.basis[[0, 2]], snake.lower, snake.upper)
    assert np.allclose(u, expected)
    # one coactivation at full excitation reaches exactly half the range of its largest joint
    half = (snake.upper - snake.lower) / 2
    assert np.isclose(np.abs(gains[0] * basis[0] / half).max(), 1.0)
    body = GaitBody(snake, basis, gains)
    try:
        assert np.allclose(body.targets(action), expected)
    finally:
        body.close()


def test_selections_top_random_and_the_joint_space(snake, snake_coacts):
    n = snake.dof_count
    assert list(select_rows(Selection("top", k=3), snake_coacts, n)) == [0, 1, 2]
    a = select_rows(Selection("random", k=3, seed=1), snake_coacts, n)
    assert np.array_equal(a, select_rows(Selection("random", k=3, seed=1), snake_coacts, n))
    draws = {tuple(select_rows(Selection("random", k=3, seed=s), snake_coacts, n)) for s in range(6)}
    assert len(draws) > 1
    usable = snake_coacts.singular_values > 1e-9 * snake_coacts.singular_values[0]
    assert all(usable[list(d)].all() for d in draws)  # never a direction the babble never moved along
    basis, gains = control_space(snake, None, Selection("joints"))
    assert np.array_equal(basis, np.eye(n))
    assert np.allclose(gains, (snake.upper - snake.lower) / 2)


@pytest.mark.parametrize("selection, words", [
    (Selection("manual", indices=(0, 2)), "from 1 to 27"),
    (Selection("manual", indices=(28,)), "from 1 to 27"),
    (Selection("top", k=0), "k must be from 1 to 27"),
    (Selection("random", k=28), "k must be from 1 to 27"),
])
def test_bad_selections_are_refused_by_name(snake, snake_coacts, selection, words):
    with pytest.raises(GaitError, match=words):
        control_space(snake, snake_coacts, selection)


def test_index_lists_parse_or_say_what_is_wrong():
    assert parse_indices("1, 2,5") == (1, 2, 5)
    for bad, words in (("1,x", "'x' is not an index"), ("", "1-based"), ("2,2", "twice")):
        with pytest.raises(GaitError, match=words):
            parse_indices(bad)


def test_reward_pays_for_the_target_velocity_and_for_low_power(snake):
    basis, gains = control_space(snake, None, Selection("joints"))
    body = GaitBody(snake, basis, gains, GaitConfig(speed=1.0, acceleration=None))
    try:
        body.velocity = np.array([1.0, 0.0, 0.0])
        body.power = 0.0
        assert body.reward()[0] == pytest.approx(1.0)
        body.velocity = np.array([0.0, 0.0, 0.0])
        still = body.reward()[1]["velocity"]
        body.velocity = np.array([0.5, 0.0, 0.0])
        assert body.reward()[1]["velocity"] > still
        body.velocity = np.array([1.0, 0.8, 0.0])  # lateral drift costs too
        assert body.reward()[1]["velocity"] < 1.0
        body.power = 5.0 * body.total_mass
        assert body.reward()[1]["energy"] < 1.0
    finally:
        body.close()


def test_target_ramps_up_at_the_initial_acceleration(snake):
    basis, gains = control_space(snake, None, Selection("joints"))
    body = GaitBody(snake, basis, gains, GaitConfig(speed=2.0, acceleration=1.0))
    try:
        assert body.target_velocity(0.5)[0] == pytest.approx(0.5)
        assert body.target_velocity(3.0)[0] == pytest.approx(2.0)
    finally:
        body.close()


def _airborne(body, height):
    c, w = body.world.client, body.world
    c.resetBasePositionAndOrientation(w.body, [0, 0, height], [0, 0, 0, 1])
    body._read()


@pytest.mark.parametrize("flight_rule", [True, False])
def test_the_flight_rule_is_switchable(snake, flight_rule):
    basis, gains = control_space(snake, None, Selection("joints"))
    body = GaitBody(snake, basis, gains, GaitConfig(flight_rule=flight_rule, max_flight=0.2, rho=0.0))
    try:
        _airborne(body, 2.0)  # 2 m up: still falling after 0.4 s
        reasons = []
        for _ in range(12):
            body.advance(np.zeros(body.k))
            reasons.append(body.failure())
        assert any("flight" in r for r in reasons) == flight_rule
        assert not any(r and "flight" not in r for r in reasons)
    finally:
        body.close()


def test_the_blow_up_rule_ends_a_gait_at_its_own_joint_speed(snake):
    """A joint faster than `max_joint_velocity` ends the gait; the same swing under babble's 80 rad/s goes on."""
    basis, gains = control_space(snake, None, Selection("joints"))
    reasons = {}
    for limit in (80.0, 0.5):
        body = GaitBody(snake, basis, gains, GaitConfig(max_joint_velocity=limit, rho=0.0))
        try:
            body.advance(np.ones(body.k))  # every joint swung to its upper limit at once
            assert 0.5 < np.abs(body.joint_velocities).max() < 80.0
            reasons[limit] = body.failure()
        finally:
            body.close()
    assert reasons == {80.0: "", 0.5: "the simulation blew up"}
    assert any("blow-up rule" in p for p in GaitConfig(max_joint_velocity=0.0).problems())
    assert any("blow-up rule" in p for p in GaitConfig(max_joint_velocity=float("inf")).problems())


def test_a_body_upside_down_has_flipped_over(snake):
    basis, gains = control_space(snake, None, Selection("joints"))
    body = GaitBody(snake, basis, gains)
    try:
        assert body.failure() == ""
        body.world.client.resetBasePositionAndOrientation(body.world.body, [0, 0, 0.05], [1, 0, 0, 0])
        body.advance(np.zeros(body.k))
        assert body.failure() == "the body flipped over"
    finally:
        body.close()


def test_observation_size_and_feet():
    sal = characters.load("salamander")
    basis, gains = control_space(sal, None, Selection("joints"))
    body = GaitBody(sal, basis, gains, GaitConfig(clock_hz=1.0))
    try:
        n = sal.dof_count
        assert body.observation().shape == (2 * n + 1 + 3 + 3 + 3 + 3 + 2 + 2 + n,)
    finally:
        body.close()
    assert set(feet(sal)) >= {"fl_limb", "fr_limb", "hl_limb", "hr_limb"}
    assert feet(characters.load("snake")) == [link.name for link in characters.load("snake").links]


@pytest.fixture(scope="module")
def kangaroo():
    return characters.load("kangaroo")


def _run_body(kangaroo, **settings):
    basis, gains = control_space(kangaroo, None, Selection("joints"))
    config = GaitConfig(alternate=("left_heel", "right_heel"), alternation_weight=0.4, clock_hz=1.0, **settings)
    return GaitBody(kangaroo, basis, gains, config)


def test_a_side_is_a_link_and_the_links_below_it(kangaroo):
    assert side_links(kangaroo, "left_heel") == {"left_heel", "left_toe"}
    assert side_links(kangaroo, "right_thigh") == {"right_thigh", "right_leg", "right_heel", "right_toe"}
    with pytest.raises(GaitError, match="no link 'left_hoof'; its links are .*left_heel"):
        side_links(kangaroo, "left_hoof")


def test_a_side_may_join_legs_as_a_trots_diagonal_pair():
    cheetah = characters.load("cheetah")
    diagonal = side_links(cheetah, "fl_thigh+hr_thigh")
    assert diagonal == side_links(cheetah, "fl_thigh") | side_links(cheetah, "hr_thigh")
    assert {"fl_paw", "hr_paw"} <= diagonal and not {"fr_paw", "hl_paw"} & diagonal
    with pytest.raises(GaitError, match="no link 'hr_hoof'"):
        side_links(cheetah, "fl_thigh+hr_hoof")
    basis, gains = control_space(cheetah, None, Selection("joints"))
    trot = GaitConfig(alternate=("fl_thigh+hr_thigh", "fr_thigh+hl_thigh"), alternation_weight=0.4)
    body = GaitBody(cheetah, basis, gains, trot)
    try:
        for _ in range(10):  # settles from its rest height onto its four paws
            body.advance(np.zeros(body.k))
        body.t = 0.25  # sin = 1: the first pair's stance, the second's swing, and all four paws are down
        assert {"fl_paw", "fr_paw", "hl_paw", "hr_paw"} <= set(body.contacts)
        assert body.alternation() == pytest.approx(0.5)
        body.contacts = {"fl_paw"}  # one paw of the stance pair is enough for its side to be down
        assert body.alternation() == pytest.approx(1.0)
    finally:
        body.close()


def test_the_footfall_term_pays_for_the_sides_taking_turns_by_the_clock(kangaroo):
    """A quarter period in, the first side is the stance side and the second must be up; near the turns either may be down."""
    body = _run_body(kangaroo)
    try:
        for _ in range(10):  # settles from its rest height onto both hind feet
            body.advance(np.zeros(body.k))
        assert {"left_toe", "right_toe"} <= set(body.contacts)
        body.t = 0.25  # sin = 1: left stance, right swing
        assert body.alternation() == pytest.approx(0.5)  # the right foot is down in its swing
        r, terms = body.reward()
        assert terms["alternation"] == pytest.approx(0.5)
        assert r == pytest.approx(body.config.velocity_weight * terms["velocity"]
                                  + body.config.energy_weight * terms["energy"] + 0.4 * 0.5)
        body.t = 0.75  # sin = -1: the sides' roles swap, and both are down still
        assert body.alternation() == pytest.approx(0.5)
        body.t = 0.0  # at a turn either may be down
        assert body.alternation() == pytest.approx(1.0)
        body.t = 0.25
        body.contacts = {"left_toe", "tail3"}  # the run's stance: the first side down, the second up
        assert body.alternation() == pytest.approx(1.0)
        body.contacts = {"right_heel"}  # the wrong side down, the stance side in the air
        assert body.alternation() == pytest.approx(0.25)
        _airborne(body, 2.0)  # a flight: the stance side in the air costs half
        body.advance(np.zeros(body.k))
        body.t = 0.25
        assert not body.contacts and body.alternation() == pytest.approx(0.75)
    finally:
        body.close()


def test_without_feet_that_take_turns_the_reward_has_no_footfall_term(kangaroo):
    basis, gains = control_space(kangaroo, None, Selection("joints"))
    body = GaitBody(kangaroo, basis, gains, GaitConfig(alternation_weight=0.4))
    try:
        body.advance(np.zeros(body.k))
        assert set(body.reward()[1]) == {"velocity", "energy"}
        assert body.config.reward_weight == pytest.approx(1.0)
    finally:
        body.close()
    assert GaitConfig(alternate=("a", "b"), alternation_weight=0.4).reward_weight == pytest.approx(1.4)


@pytest.mark.parametrize("settings, words", [
    ({"alternate": ("left_heel",)}, "two different links"),
    ({"alternate": ("left_heel", "left_heel")}, "two different links"),
    ({"alternate": ("left_heel", "right_heel"), "clock_hz": 0.0}, "follow the clock"),
    ({"alternate": ("left_heel", "right_heel")}, "footfall weight above 0"),
    ({"alternation_weight": -1.0}, "footfall weight must be 0 or more"),
])
def test_bad_footfall_settings_are_named(settings, words):
    problems = GaitConfig(**settings).problems()
    assert any(words in p for p in problems), problems


def test_a_policys_json_list_of_feet_reads_back_as_the_same_settings():
    saved = GaitConfig(alternate=("left_heel", "right_heel"), alternation_weight=0.4)
    assert GaitConfig(**{**saved.__dict__, "alternate": ["left_heel", "right_heel"]}) == saved


def test_a_pattern_adds_its_sinusoids_on_the_clock_to_the_action(snake, snake_coacts):
    """The rhythm is A·sin(clock) on each row, added to the action and clipped; the observation keeps the policy's own."""
    basis, gains = control_space(snake, snake_coacts, Selection("manual", indices=(1, 3)))
    body = GaitBody(snake, basis, gains, GaitConfig(clock_hz=1.0, pattern=(0.0, -0.5)))
    plain = GaitBody(snake, basis, gains, GaitConfig(clock_hz=1.0))
    try:
        action = np.array([0.2, 0.8])
        body.t = 0.25  # sin = 1
        assert np.allclose(body.excitation(action), [0.2, 0.3])
        body.t = 0.75  # sin = -1: 0.8 + 0.5 clipped to the action range
        assert np.allclose(body.excitation(action), [0.2, 1.0])
        phased = GaitBody(snake, basis, gains, GaitConfig(clock_hz=1.0, pattern=(0.0, -0.5), pattern_phase=(0.0, 0.25)))
        phased.t = 0.0  # sin(2π(0 + 0.25)) = 1: a quarter cycle ahead
        assert np.allclose(phased.excitation(action), [0.2, 0.3])
        phased.close()
        body.t = plain.t = 0.25
        body.advance(action)
        plain.advance(np.array([0.2, 0.3]))
        assert np.allclose(body.world.joint_state()[0], plain.world.joint_state()[0])  # the same PD targets
        assert np.allclose(body.observation()[-2:], action)  # the last action in the observation is the policy's
    finally:
        body.close()
        plain.close()
    with pytest.raises(GaitError, match="one amplitude per coactivation of the control space \\(2\\), got 3"):
        GaitBody(snake, basis, gains, GaitConfig(clock_hz=1.0, pattern=(0.1, 0.2, 0.3)))


@pytest.mark.parametrize("settings, words", [
    ({"pattern": (0.3,), "clock_hz": 0.0}, "plays on the clock"),
    ({"pattern": (1.5,)}, "within [-1, 1]"),
    ({"pattern": (float("nan"),)}, "within [-1, 1]"),
    ({"pattern": (0.3, 0.2), "pattern_phase": (0.5,)}, "one phase per amplitude"),
    ({"pattern": (0.3,), "pattern_phase": (1.0,)}, "from 0 up to 1"),
])
def test_bad_patterns_are_named(settings, words):
    problems = GaitConfig(**settings).problems()
    assert any(words in p for p in problems), problems
    assert GaitConfig(pattern=[0, -0.3]) == GaitConfig(pattern=(0.0, -0.3))  # a policy's JSON list reads back the same


def test_turn_shares_tell_feet_that_keep_the_clock_from_feet_that_ignore_it():
    fps, hz = 30.0, 1.0
    t = np.arange(90) / fps
    left_turn = np.sin(2 * np.pi * hz * t) > 0
    contacts = np.stack([left_turn, ~left_turn, np.ones_like(left_turn)], axis=1)  # left, right, a foot always down
    run = GaitRun(fps, ["l", "r", "x"], np.zeros((90, 3, 3)), np.zeros((90, 3, 4)), np.zeros((90, 3)), contacts,
                  np.zeros(90), np.zeros((90, 1)), np.zeros((90, 1)), False, None, "")
    kept = turn_shares(run, [{"l"}, {"r"}], hz)
    assert kept == [{"stance": 1.0, "swing": 0.0}, {"stance": 1.0, "swing": 0.0}]
    ignored = turn_shares(run, [{"x"}, {"r"}], hz)  # always down: as often in its swing as in its stance
    assert ignored[0] == {"stance": 1.0, "swing": 1.0}
