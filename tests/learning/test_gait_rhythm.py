"""bench.gait_rhythm: a joint-space rhythm carried into a control space as a --pattern."""

import numpy as np
import pytest

from bench.gait_rhythm import TROT, fit_pattern, joint_amplitudes, pattern_text, trot_pattern
from service.body import character as characters
from service.learning.walking import GAITS
from service.motion.gait import load_gait_policy


def test_a_rhythm_inside_the_control_space_comes_back_as_the_pattern_that_made_it():
    rng = np.random.default_rng(3)
    basis, gains = rng.normal(size=(3, 8)), rng.uniform(0.5, 2.0, 3)
    amplitudes, phases = np.array([0.7, 0.2, 0.45]), np.array([0.1, 0.55, 0.9])
    z = (amplitudes * np.exp(2j * np.pi * phases)) @ (gains[:, None] * basis)
    got_a, got_p, residual = fit_pattern(basis, gains, z)
    np.testing.assert_allclose(got_a, amplitudes, atol=1e-12)
    np.testing.assert_allclose(got_p, phases, atol=1e-12)
    assert residual < 1e-12
    # later on the clock by a quarter cycle; an amplitude past the action range is cut to it
    _, shifted, _ = fit_pattern(basis, gains, z, shift=0.25)
    np.testing.assert_allclose(shifted, (phases + 0.25) % 1.0, atol=1e-12)
    big, _, _ = fit_pattern(basis, gains, 3 * z)
    np.testing.assert_allclose(big, [1.0, 0.6, 1.0], atol=1e-12)
    # a rhythm with a part outside the span: the residual says how much
    outside = z + np.linalg.svd(basis)[2][-1] * np.linalg.norm(z)
    assert fit_pattern(basis, gains, outside)[2] == pytest.approx(1 / np.sqrt(2), rel=1e-9)


def test_the_trot_moves_each_diagonal_pair_together_and_the_pairs_half_a_cycle_apart():
    cheetah = characters.load("cheetah")
    z = joint_amplitudes(cheetah, TROT)
    dof = {n: i for i, n in enumerate(cheetah.dof_names)}
    swing = {leg: z[dof[f"{j}.pitch"]] for leg, j in (("fl", "fl_shoulder"), ("fr", "fr_shoulder"),
                                                       ("hl", "hl_hip"), ("hr", "hr_hip"))}
    assert swing["fr"] == pytest.approx(-swing["fl"]) and swing["hl"] == pytest.approx(-swing["hr"])
    assert np.angle(swing["hr"] / swing["fl"]) / (2 * np.pi) == pytest.approx(TROT.hind_phase)
    assert np.count_nonzero(z) == 12  # swing, knee and ankle of four legs; the rest of the body still
    assert pattern_text([4, 7], np.array([0.5, 0.01]), np.array([0.25, 0.5])) == "4:0.500@0.250"


@pytest.mark.slow
def test_a_fresh_babble_gives_the_committed_trots_pattern():
    """The committed trot's --pattern is what bench.gait_rhythm gives from the cheetah's babble, made afresh here."""
    config = load_gait_policy(GAITS / "cheetah-1mps-trot-top24.pt").meta["config"]
    text, residual = trot_pattern(24)
    terms = {int(i): tuple(map(float, ap.split("@"))) for i, ap in (t.split(":") for t in text.split(","))}
    committed = {i + 1: (a, p) for i, (a, p) in enumerate(zip(config["pattern"], config["pattern_phase"])) if a}
    assert terms.keys() == committed.keys()
    for i, (a, p) in terms.items():
        assert a == pytest.approx(committed[i][0], abs=1e-9) and p == pytest.approx(committed[i][1], abs=1e-9), i
    assert config["clock_hz"] == TROT.hz and 0.0 < residual < 0.1
