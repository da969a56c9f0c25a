"""The joint-space rhythm behind the committed cheetah trot's `--pattern`, fitted to its coactivations.

A trot is easy to write joint by joint: each leg's swing (shoulder or hip pitch), knee and
ankle follow one sinusoid at the clock's frequency, each with its own amplitude and phase,
the diagonal pairs half a cycle apart. A knee's sinusoid is centred on its straight pose, so
the joint limit cuts off the half that would bend it backwards and leaves the lift. Such a
rhythm is one complex amplitude per DOF; its least-squares fit in the span of a control
space, divided by the coactivations' excitation gains, gives each coactivation's amplitude
and phase on the clock: what `coactive walk --pattern` takes (docs/design/gait.md, *A trot
from a rhythm laid out in the joint space*, says how the rhythm below was found).

    python -m bench.gait_rhythm      # the trot's --pattern on the cheetah's top 24 coactivations
"""

from __future__ import annotations

import argparse
from dataclasses import dataclass

import numpy as np

from service.body import character as characters
from service.body.character import Character
from service.dance.coactivation_cache import prepared_coactivations
from service.motion.gait import Selection, control_space

# leg: (swing joint, knee, ankle, +1 for a front leg and -1 for a hind one, whose knee bends the other way)
LEGS = {"fl": ("fl_shoulder", "fl_knee", "fl_ankle", 1), "fr": ("fr_shoulder", "fr_knee", "fr_ankle", 1),
        "hl": ("hl_hip", "hl_knee", "hl_ankle", -1), "hr": ("hr_hip", "hr_knee", "hr_ankle", -1)}
TROT_LEGS = {"fl": 0.0, "hr": 0.0, "fr": 0.5, "hl": 0.5}  # each leg's phase in cycles: the diagonal pairs in turn
SMALLEST = 0.02  # a coactivation's amplitude under this share of the action range is left out of the pattern


@dataclass(frozen=True)
class JointRhythm:
    """One sinusoid per leg joint on a clock of `hz`: the swing `swing`·sin(φ), the knee
    `knee`·sin(φ + `knee_phase`), the ankle `ankle`·sin(φ + `ankle_phase`) (rad; phases in
    cycles), φ the leg's phase on the clock, the hind legs `hind_phase` cycles later."""

    hz: float
    swing: float
    knee: float
    knee_phase: float
    ankle: float
    ankle_phase: float
    hind_phase: float
    legs: tuple[tuple[str, float], ...] = tuple(TROT_LEGS.items())


# the trot the committed cheetah-1mps-trot-top24.pt trains under (found by search: docs/design/gait.md)
TROT = JointRhythm(hz=3.634, swing=0.425, knee=0.954, knee_phase=0.606, ankle=0.689, ankle_phase=0.478,
                   hind_phase=-0.189)
TROT_SHIFT = 0.125  # cycles the whole rhythm moves on the clock, so that its footfalls fall in the footfall term's halves


def joint_amplitudes(character: Character, rhythm: JointRhythm) -> np.ndarray:
    """z (n,) complex: DOF j moves as Im(z_j·e^{iωt}), the rhythm at the clock's phase ωt."""
    index = {name: i for i, name in enumerate(character.dof_names)}
    z = np.zeros(character.dof_count, dtype=complex)
    for leg, offset in rhythm.legs:
        swing, knee, ankle, front = LEGS[leg]
        phase = 2 * np.pi * (offset + (rhythm.hind_phase if front < 0 else 0.0))
        z[index[f"{swing}.pitch"]] = rhythm.swing * np.exp(1j * phase)
        z[index[knee]] = front * rhythm.knee * np.exp(1j * (phase + 2 * np.pi * rhythm.knee_phase))
        z[index[ankle]] = -front * rhythm.ankle * np.exp(1j * (phase + 2 * np.pi * rhythm.ankle_phase))
    return z


def fit_pattern(basis: np.ndarray, gains: np.ndarray, z: np.ndarray, shift: float = 0.0
                ) -> tuple[np.ndarray, np.ndarray, float]:
    """The pattern whose excitations a_i(t) = A_i·sin(2π(f·t + P_i)) come closest to the rhythm z.

    Parameters
    ----------
    basis, gains : np.ndarray
        The control space C(k) (k, n) and its excitation gains (k,), as `control_space` gives them.
    z : np.ndarray
        The rhythm's complex amplitude per DOF (`joint_amplitudes`).
    shift : float
        Cycles added to every phase: the same rhythm, later on the clock.

    Returns
    -------
    amplitudes, phases : np.ndarray
        A_i, cut to the action range [0, 1], and P_i in [0, 1).
    residual : float
        |fit - z| / |z| before the cut: the share of the rhythm the space cannot hold.
    """
    targets = np.asarray(gains, dtype=float)[:, None] * np.asarray(basis, dtype=float)  # u = a @ targets
    a, *_ = np.linalg.lstsq(targets.T.astype(complex), z, rcond=None)
    residual = float(np.linalg.norm(a @ targets - z) / np.linalg.norm(z))
    return np.minimum(np.abs(a), 1.0), (np.angle(a) / (2 * np.pi) + shift) % 1.0, residual


def pattern_text(indices: list[int], amplitudes: np.ndarray, phases: np.ndarray) -> str:
    """`--pattern` terms I:A@P for the 1-based coactivations `indices`, those under `SMALLEST` left out."""
    return ",".join(f"{i}:{a:.3f}@{p:.3f}" for i, a, p in zip(indices, amplitudes, phases) if a >= SMALLEST)


def trot_pattern(k: int = 24) -> tuple[str, float]:
    """The trot's --pattern on the cheetah's top k coactivations (its cached babble) and the fit's residual."""
    cheetah = characters.load("cheetah")
    coacts, _ = prepared_coactivations(cheetah)
    indices = list(range(1, k + 1))
    basis, gains = control_space(cheetah, coacts, Selection(kind="manual", indices=tuple(indices)))
    amplitudes, phases, residual = fit_pattern(basis, gains, joint_amplitudes(cheetah, TROT), TROT_SHIFT)
    return pattern_text(indices, amplitudes, phases), residual


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--top", type=int, default=24, help="fit to the top K coactivations (default: %(default)s)")
    args = parser.parse_args()
    text, residual = trot_pattern(args.top)
    print(f"--clock-hz {TROT.hz} --pattern {text}")
    print(f"(the top {args.top} coactivations leave {residual:.1%} of the rhythm out)")


if __name__ == "__main__":
    main()
