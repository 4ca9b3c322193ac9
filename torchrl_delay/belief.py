"""VDPO's delayed policy: a causal transformer over (s_{t-Δ}, a_{t-Δ}, ..., a_{t-1}).

Token i (i = 0..Δ-1) embeds the observed state s_{t-Δ} with the action a_{t-Δ+i} and the
position i; after causal self-attention, token i stands for the state s_{t-Δ+i+1} that the
first i + 1 actions led to. Two heads read every token: a linear decoder reconstructs that
state (trained by regression on the true states, learner-side data), and a tanh-Gaussian
policy head gives the action distribution for it (trained by the KL divergence to the
reference policy at the true state). The agent acts with the last token's distribution:
π(· | x_t) for s_t. (Wu et al., "Variational Delayed Policy Optimization", NeurIPS 2024.)

The architecture and initialisation are those of the authors' ``belief.py``: each block
normalises its input and adds the attention to the normalised input (``x = norm(x);
x = x + attn(x); x = x + mlp(norm(x))``), and every linear and embedding weight starts
from N(0, 0.02) with zero biases (the attention's fused input projection keeps PyTorch's
initialisation there too).
"""

from __future__ import annotations

import torch
from tensordict import TensorDictBase
from tensordict.nn import TensorDictModuleBase
from tensordict.utils import NestedKey
from torch import nn

from torchrl_delay.models import samples

__all__ = ["BeliefTransformer", "DelayedBeliefPolicy", "gaussian_kl"]


def gaussian_kl(loc: torch.Tensor, scale: torch.Tensor, ref_loc: torch.Tensor,
                ref_scale: torch.Tensor) -> torch.Tensor:
    """KL(N(loc, scale) ‖ N(ref_loc, ref_scale)) per dimension (diagonal Gaussians)."""
    return (torch.log(ref_scale / scale)
            + (scale.pow(2) + (loc - ref_loc).pow(2)) / (2 * ref_scale.pow(2)) - 0.5)


class _Block(nn.Module):
    """Causal self-attention on the normalised tokens with a residual from them, then an MLP
    with a pre-norm residual (VDPO's block)."""

    def __init__(self, width: int, heads: int, length: int, dropout: float) -> None:
        super().__init__()
        self.norm1, self.norm2 = nn.LayerNorm(width), nn.LayerNorm(width)
        self.attention = nn.MultiheadAttention(width, heads, dropout=dropout, batch_first=True)
        self.mlp = nn.Sequential(nn.Linear(width, width), nn.GELU(), nn.Linear(width, width),
                                 nn.Dropout(dropout))
        self.drop = nn.Dropout(dropout)
        self.register_buffer("causal", ~torch.tril(torch.ones(length, length, dtype=torch.bool)))

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        x = self.norm1(x)
        attended = self.attention(x, x, x, attn_mask=self.causal, need_weights=False)[0]
        x = x + self.drop(attended)
        return x + self.mlp(self.norm2(x))


class BeliefTransformer(nn.Module):
    """(s_{t-Δ} (..., S), actions (..., Δ, A)) -> (states (..., Δ, S), loc, scale (..., Δ, A)).

    ``loc`` and ``scale`` parameterise the pre-tanh Gaussian of each token's action; the log
    std is squashed into [log_std_min, log_std_max] (VDPO's code: -5, 2).
    """

    def __init__(self, state_size: int, action_size: int, length: int, width: int = 256,
                 heads: int = 1, layers: int = 3, dropout: float = 0.1,
                 log_std_min: float = -5.0, log_std_max: float = 2.0) -> None:
        super().__init__()
        if width % heads:
            raise ValueError(f"width: got {width}; allowed: a multiple of heads ({heads})")
        if length < 1:
            raise ValueError(f"length: got {length}; allowed: Δ >= 1 (VDPO has no delay-free "
                             "case)")
        self.length, self.log_std_min, self.log_std_max = length, log_std_min, log_std_max
        self.state_embedding = nn.Linear(state_size, width)
        self.action_embedding = nn.Linear(action_size, width)
        self.position = nn.Embedding(length, width)
        self.mix = nn.Linear(2 * width, width)
        self.embedding_norm, self.out_norm = nn.LayerNorm(width), nn.LayerNorm(width)
        self.embedding_drop = nn.Dropout(dropout)
        self.blocks = nn.ModuleList(_Block(width, heads, length, dropout) for _ in range(layers))
        self.decoder = nn.Linear(width, state_size)
        self.policy = nn.Sequential(nn.Linear(width, width), nn.ReLU(), nn.Linear(width, width),
                                    nn.ReLU())
        self.loc, self.log_std = nn.Linear(width, action_size), nn.Linear(width, action_size)
        self.apply(_initialise)

    def head_parameters(self) -> list[nn.Parameter]:
        """The policy head's parameters: all the KL term trains (the rest is the belief's
        encoder and decoder, trained by reconstruction alone)."""
        return [*self.policy.parameters(), *self.loc.parameters(), *self.log_std.parameters()]

    def tokens(self, state: torch.Tensor, actions: torch.Tensor) -> torch.Tensor:
        batch = actions.shape[:-2]
        flat_actions = actions.reshape(-1, self.length, actions.shape[-1])
        states = self.state_embedding(state.reshape(-1, state.shape[-1])).unsqueeze(1)
        mixed = self.mix(torch.cat([states.expand(-1, self.length, -1),
                                    self.action_embedding(flat_actions)], -1))
        x = self.embedding_drop(self.embedding_norm(mixed + self.position.weight))
        for block in self.blocks:
            x = block(x)
        return self.out_norm(x).reshape(*batch, self.length, -1)

    def head(self, tokens: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        """The pre-tanh Gaussian (loc, scale) of each token's action."""
        hidden = self.policy(tokens)
        log_std = self.log_std_min + 0.5 * (self.log_std_max - self.log_std_min) * (
            torch.tanh(self.log_std(hidden)) + 1)
        return self.loc(hidden), log_std.exp()

    def forward(self, state: torch.Tensor, actions: torch.Tensor
                ) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
        tokens = self.tokens(state, actions)
        return self.decoder(tokens), *self.head(tokens)


def _initialise(module: nn.Module) -> None:
    """VDPO's initialisation: N(0, 0.02) weights, zero biases, unit layer norms."""
    if isinstance(module, nn.Linear | nn.Embedding):
        nn.init.normal_(module.weight, mean=0.0, std=0.02)
        if isinstance(module, nn.Linear) and module.bias is not None:
            nn.init.zeros_(module.bias)
    elif isinstance(module, nn.LayerNorm):
        nn.init.ones_(module.weight)
        nn.init.zeros_(module.bias)


class DelayedBeliefPolicy(TensorDictModuleBase):
    """Acts with the last token of a [`BeliefTransformer`][torchrl_delay.belief.BeliefTransformer]:
    a' = low + (high - low) (tanh(u) + 1) / 2, u ~ N(loc, scale) under ``ExplorationType.RANDOM``;
    the squashed loc otherwise, outside any exploration context included (as TorchRL's actors).

    Reads only what the delayed agent observes: ``state_key`` (s_{t-Δ}) and ``history_key``
    (a_{t-Δ}, ..., a_{t-1}).
    """

    def __init__(self, belief: BeliefTransformer, low: torch.Tensor, high: torch.Tensor,
                 state_key: NestedKey = "observation", history_key: NestedKey = "action_history",
                 action_key: NestedKey = "action") -> None:
        super().__init__()
        self.belief = belief
        self.register_buffer("shift", (high + low) / 2)
        self.register_buffer("half_range", (high - low) / 2)
        self.in_keys, self.out_keys = [state_key, history_key], [action_key]

    def forward(self, tensordict: TensorDictBase) -> TensorDictBase:
        state, history = (tensordict.get(k) for k in self.in_keys)
        deterministic = not samples()  # TorchRL's default outside a context: the mode
        training = self.belief.training
        if deterministic:  # evaluation: no dropout either
            self.belief.eval()
        try:
            _, loc, scale = self.belief(state, history.to(state.dtype))
        finally:
            self.belief.train(training)
        loc, scale = loc[..., -1, :], scale[..., -1, :]
        pre_tanh = loc if deterministic else loc + scale * torch.randn_like(loc)
        tensordict.set(self.out_keys[0], self.shift + self.half_range * torch.tanh(pre_tanh))
        return tensordict
