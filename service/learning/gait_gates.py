"""Automatic coactivation selection learned during training: a gate per coactivation and a sparsity cost.

A gait trained with `Selection("auto", k=K)` acts through the top K coactivations (the
pool), and its Gaussian policy's mean is gated: μ = g ⊙ f(obs), g = sigmoid(ℓ) with one
learned logit ℓ_i per coactivation. PPO's own loss moves the gates (a gate opens where
exciting its coactivation earns advantage), and a sparsity cost λ·Σ g_i closes those that
earn less than λ, so training settles on a few coactivations of the pool. The cost enters
as its gradient, added to each logit's gradient by a hook, which leaves SB3's PPO loss and
optimiser as they are. The covariance stays fixed, as the seed has it.

Adam moves every parameter by about one learning rate a step whatever its gradient, too
slowly for a gate to cross from open to closed in a gait's few thousand steps; so the
logit is scaled, g = sigmoid(r·θ), and a step moves r·θ r times as far. The scale changes
the gates' speed, not the balance between the cost and the advantage, which both reach θ
through the same factor r.

The gates stay where they start for the first `GATE_WARMUP` share of training. SB3
initialises the action layer near zero, so at first the mean f(obs) is about 0 and PPO's
gradient on the gates with it; Adam scales whatever gradient a parameter has to about one
learning rate a step, so the cost alone would shut every gate, whatever λ, before f learns
anything the gates could keep.

After training, the coactivations whose gate is under `GATE_OPEN` are dropped
(`prune`): the gates are folded into the action layer and the closed coactivations' rows
leave the control space, the action layer and the observation's last-action block (their
constant normalised input folded into the first layer's bias), so the exported policy is
an ordinary `GaitPolicy` on the coactivations it chose, and plays exactly what was judged.
"""

from __future__ import annotations

import numpy as np
import torch
from stable_baselines3.common.policies import ActorCriticPolicy
from stable_baselines3.common.distributions import DiagGaussianDistribution

from service.motion.gait import DEFAULT_SPARSITY, GaitPolicy

GATE_OPEN = 0.5  # a coactivation whose gate is under this after training is dropped
GATE_RATE = 20.0  # r: a gate's logit moves r learning rates a step
GATE_WARMUP = 0.5  # share of the training budget before the gates start to learn


class GatedPolicy(ActorCriticPolicy):
    """SB3's MLP actor-critic with the action mean gated per coactivation; see the module docstring.

    Parameters
    ----------
    gate_sparsity : float
        λ, the cost of an open gate per optimiser step (0: gates learn with no cost).
    gate_init : float
        The logits' starting value (1.0: every gate starts at 0.73, open).
    gate_rate : float
        r, how many times faster than a weight of the network a logit moves.
    """

    def __init__(self, *args, gate_sparsity: float = DEFAULT_SPARSITY, gate_init: float = 1.0, gate_rate: float = GATE_RATE,
                 **kwargs):
        self.gate_sparsity, self.gate_init, self.gate_rate = float(gate_sparsity), float(gate_init), float(gate_rate)
        self.gates_learn = True  # False: the gates get no gradient (training's warm-up sets it)
        super().__init__(*args, **kwargs)

    def _build(self, lr_schedule) -> None:
        # before the base builds its optimiser over self.parameters(), so Adam updates the gates too
        k = int(np.prod(self.action_space.shape))
        self.gate_logits = torch.nn.Parameter(torch.full((k,), self.gate_init / self.gate_rate), requires_grad=True)
        self.gate_logits.register_hook(self._sparsity_gradient)
        super()._build(lr_schedule)
        if not isinstance(self.action_dist, DiagGaussianDistribution):
            raise TypeError("gated gait policies need a Box action space (a Gaussian policy)")

    def _sparsity_gradient(self, grad: torch.Tensor) -> torch.Tensor:
        if not self.gates_learn:
            return torch.zeros_like(grad)
        # d(λ·Σ sigmoid(r·θ))/dθ
        g = torch.sigmoid(self.gate_rate * self.gate_logits.detach())
        return grad + self.gate_sparsity * self.gate_rate * g * (1.0 - g)

    def _gates(self) -> torch.Tensor:
        return torch.sigmoid(self.gate_rate * self.gate_logits)

    def gates(self) -> np.ndarray:
        """g = sigmoid(r·θ), one per coactivation of the pool."""
        return self._gates().detach().cpu().numpy().astype(np.float64)

    def _get_action_dist_from_latent(self, latent_pi: torch.Tensor):
        mean = self.action_net(latent_pi) * self._gates()
        return self.action_dist.proba_distribution(mean, self.log_std)

    def _get_constructor_parameters(self) -> dict:
        return {**super()._get_constructor_parameters(), "gate_sparsity": self.gate_sparsity,
                "gate_init": self.gate_init, "gate_rate": self.gate_rate}


def kept(gates: np.ndarray, threshold: float = GATE_OPEN) -> np.ndarray:
    """0-based pool positions whose gate is open (at least the widest one, so a gait never loses all control)."""
    gates = np.asarray(gates, dtype=float)
    open_ = np.flatnonzero(gates >= threshold)
    return open_ if len(open_) else np.array([int(np.argmax(gates))])


def prune(policy: GaitPolicy, gates: np.ndarray, keep: np.ndarray) -> GaitPolicy:
    """The gait policy on the `keep` coactivations of its pool, the gates folded in; see the module docstring.

    The last k entries of a gait's observation are the last action (`GaitBody.observation`);
    a dropped coactivation's is always 0 there, so its normalised value is a constant the
    first layer's bias absorbs. The result acts as the gated policy with the dropped
    actions held at 0.
    """
    gates, keep = np.asarray(gates, dtype=float), np.asarray(keep, dtype=int)
    k = len(policy.basis)
    drop = np.setdiff1d(np.arange(k), keep)
    size = len(policy.obs_mean)
    cols_drop = size - k + drop
    layers = [(w.copy(), b.copy()) for w, b in policy.layers]
    # the dropped last-action inputs: raw 0, normalised and clipped as `GaitPolicy.act` does
    z = np.clip((0.0 - policy.obs_mean[cols_drop]) / np.sqrt(policy.obs_var[cols_drop] + 1e-8),
                -policy.clip_obs, policy.clip_obs)
    w0, b0 = layers[0]
    b0 = b0 + w0[:, cols_drop] @ z
    cols_keep = np.setdiff1d(np.arange(size), cols_drop)
    layers[0] = (w0[:, cols_keep], b0)
    w, b = layers[-1]
    w, b = w * gates[:, None], b * gates
    layers[-1] = (w[keep], b[keep])
    meta = {**policy.meta, "gates": [float(x) for x in gates], "gate_kept": [int(i) for i in keep]}
    return GaitPolicy(layers, policy.obs_mean[cols_keep], policy.obs_var[cols_keep], policy.clip_obs,
                      policy.basis[keep], policy.gains[keep], meta)
