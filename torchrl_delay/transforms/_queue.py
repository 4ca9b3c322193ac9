"""The arrival queue behind ``DelayedObservation``: ring buffers indexed by a shared tick.

Plain tensors, no TensorDict: the transform translates between the two. One tick passes per
``env.step`` for the whole batch; environment i's episode began at tick ``start[i]``, so its
state s_n (generated at tick start[i] + n) sits in slot (start[i] + n) mod window of every
ring. Rings are slot-major, (window, B, ...): writing the states of a tick is one contiguous
copy per ring, and a rule that uses the same tick for every environment (the conservative
one) reads one contiguous slot: O(1) a step.

It is a plain object rather than buffers of the ``nn.Module`` transform because attribute
writes on a module cost microseconds each, and this state changes every step.
"""

from __future__ import annotations

import torch

from torchrl_delay.delays import DelayProcess
from torchrl_delay.transforms.rules import RuleStep, UsageRule, per_env

__all__ = ["ArrivalQueue", "merge_decisions"]

NEVER = torch.iinfo(torch.long).max // 4  # the arrival tick of a slot that holds no state


def _trailing_ones(tensor: torch.Tensor, dims: int) -> torch.Tensor:
    return tensor.reshape(*tensor.shape, *([1] * dims))


def merge_decisions(new: RuleStep, old: RuleStep, reset: torch.Tensor) -> RuleStep:
    """``new`` for the environments in ``reset``, ``old`` for the others.

    ``late``, ``skipped`` and ``frozen`` are events to count, so only the reset rows' new
    ones are kept.
    """

    def pick(new_value, old_value, fill):
        if new_value is None and old_value is None:
            return None
        new_value = fill if new_value is None else new_value
        old_value = fill if old_value is None else old_value
        return torch.where(reset, new_value, old_value)

    return RuleStep(
        used=pick(new.used, old.used, 0),
        decided=pick(new.decided, old.decided, 0),
        no_state=pick(new.no_state, old.no_state, False),
        reused=pick(new.reused, old.reused, False),
        late=None if new.late is None else new.late & reset,
        skipped=None if new.skipped is None else torch.where(reset, new.skipped, 0),
        frozen=None if new.frozen is None else new.frozen & reset,
    )


class ArrivalQueue:
    """Generated states, their delays, arrival ticks and feedback, plus the action history.

    Args:
        window: ring slots (the oldest state a rule may read is window - 1 ticks old).
        history_length: how many executed actions to keep.
        feedback: also keep each state's delay, reward, done flag and return (the episode's
            rewards before it), for the info entries.
        state_templates: one (B, *shape) tensor per delayed entry (sets shapes and dtypes).
        action_template, reward_template: (B, *shape) tensors for the action and the reward.
        delay: the delay process; its per-environment memory lives here.
        generator: the seeded generator for the delays.
    """

    def __init__(
        self,
        window: int,
        history_length: int,
        state_templates: list[torch.Tensor],
        action_template: torch.Tensor,
        reward_template: torch.Tensor,
        delay: DelayProcess,
        generator: torch.Generator,
        feedback: bool = True,
    ):
        n_envs = action_template.shape[0]
        device = action_template.device
        self.window, self.n_envs, self.delay, self.generator = window, n_envs, delay, generator

        def ring(template: torch.Tensor | None, dtype=None, fill=0):
            shape = () if template is None else template.shape[1:]
            dtype = template.dtype if dtype is None else dtype
            return torch.full((window, n_envs, *shape), fill, dtype=dtype, device=device)

        self.states = [ring(t) for t in state_templates]
        self.feedback = feedback
        self.rewards = ring(reward_template) if feedback else None
        self.dones = ring(None, torch.bool, False) if feedback else None
        self.delays = ring(None, torch.long) if feedback else None
        self.returns = ring(reward_template) if feedback else None
        #: each env's return so far: the sum of its episode's rewards up to the newest state
        self.running_return = torch.zeros_like(reward_template) if feedback else None
        self.arrival = ring(None, torch.long, NEVER)
        self.history = torch.zeros(
            n_envs,
            history_length,
            *action_template.shape[1:],
            dtype=action_template.dtype,
            device=device,
        )
        self.tick = 0
        self.latest_start = 0
        self.start = torch.zeros(n_envs, dtype=torch.long, device=device)
        self.used: int | torch.Tensor = -1
        self.decided: int | torch.Tensor = -1
        self.no_state: torch.Tensor | None = None
        self.last_decision: RuleStep | None = None
        self.last_used: list[torch.Tensor] = []  # copies of the last used entries (reuse)
        self.late_count = torch.zeros(n_envs, dtype=torch.long, device=device)
        self.late_states = torch.zeros(n_envs, dtype=torch.long, device=device)
        self.skipped_states = torch.zeros(n_envs, dtype=torch.long, device=device)
        self.frozen_steps = torch.zeros(n_envs, dtype=torch.long, device=device)
        self.unused_at_episode_end = torch.zeros(n_envs, dtype=torch.long, device=device)
        self.process_state = delay.initial_state(n_envs, device)
        self.rows = torch.arange(n_envs, device=device)
        self.sent_action: torch.Tensor | None = None  # set by the inverse pass of a step

    # --------------------------------------------------------------- writing
    def draw_delays(self, reset: torch.Tensor | None = None) -> torch.Tensor:
        """One delay per environment; at a reset only the reset rows' process memory moves."""
        delays, state = self.delay.sample(self.n_envs, self.generator, self.process_state)
        if delays.shape != (self.n_envs,):
            raise ValueError(
                f"delay process {self.delay!r} returned delays of shape {tuple(delays.shape)}; "
                f"the batch has {self.n_envs} environments, so (n_envs,) = ({self.n_envs},) "
                "is required"
            )
        if reset is not None and state is not None:
            state = torch.where(reset, state, self.process_state)
        self.process_state = state
        return delays

    def record(self, states, delays, reward, done, rows: torch.Tensor | None = None) -> None:
        """Stores the states generated at this tick (for every env, or the given rows).

        ``delays`` may be ``None`` when no rule or output can observe them.
        """
        slot = self.tick % self.window
        index = slot if rows is None else (slot, rows)
        for ring, value in zip(self.states, states, strict=True):
            ring[index] = value if rows is None else value[rows]
        if delays is not None:
            self.arrival[index] = delays + self.tick
        if self.feedback:
            self.delays[index] = delays
            self.rewards[index] = reward
            self.dones[index] = done
            if rows is None:  # a step: s_{t+1}'s return adds r_t
                self.running_return = self.running_return + reward
            else:  # a reset: s_0's return is 0
                self.running_return[rows] = 0
            self.returns[index] = self.running_return if rows is None else 0

    def push_action(self, executed: torch.Tensor) -> None:
        """Appends the action executed at this tick to the history (a fresh tensor)."""
        if self.history.shape[1]:
            self.history = torch.cat([self.history[:, 1:], executed.unsqueeze(1)], dim=1)

    def begin_episodes(self, reset: torch.Tensor, first: bool) -> torch.Tensor:
        """Starts a new episode at this tick for the ``reset`` rows; returns their indices."""
        rows = torch.nonzero(reset)[:, 0]
        tick = self.tick
        start = self.start
        if not first:
            decided = per_env(self.decided, start)
            # States generated after the last decided one, up to s_T of this tick, never
            # reach the agent: count them.
            self.unused_at_episode_end[rows] += (tick - torch.maximum(decided, start - 1))[rows]
        self.start = torch.where(reset, tick, start)
        if rows.numel():
            self.latest_start = tick
        self.used = torch.where(reset, tick - 1, per_env(self.used, start))
        self.decided = torch.where(reset, tick - 1, per_env(self.decided, start))
        self.late_count = torch.where(reset, 0, self.late_count)
        # Slots still hold the previous episode's states and arrivals: the rules only read
        # ticks >= start, so they need no clearing.
        self.history = torch.where(_trailing_ones(reset, self.history.ndim - 1), 0, self.history)
        self.process_state = self.delay.reset_state(self.process_state, reset)
        return rows

    # --------------------------------------------------------------- a clock from outside
    def expect(self, tick: int) -> None:
        """Moves the clock to ``tick`` on an outside clock (a live link's ticks): the state
        of ``tick`` is being generated and has not arrived."""
        self.tick = tick
        self.arrival[tick % self.window] = NEVER

    def restart(self, tick: int, first: bool) -> None:
        """Every environment's episode begins at ``tick`` on an outside clock: the previous
        episodes end at ``tick - 1`` (their counters as `begin_episodes` keeps them) and
        nothing of the new one is used or decided yet."""
        self.tick = tick - 1
        self.begin_episodes(torch.ones(self.n_envs, dtype=torch.bool, device=self.start.device),
                            first)
        self.start = torch.full_like(self.start, tick)
        self.used = self.decided = torch.full_like(self.start, tick - 1)
        self.latest_start = tick
        self.expect(tick)

    # --------------------------------------------------------------- deciding and reading
    def decide(self, rule: UsageRule, reset: torch.Tensor | None = None) -> RuleStep:
        """Runs the rule at this tick; at a partial reset, only for the ``reset`` rows.

        The other environments were decided by this tick's step already and keep that
        decision (deciding again would advance the normal rule twice, count late states twice).
        """
        decision = rule.step(self.tick, self.start, self.latest_start, self.used, self.arrival)
        if reset is not None and self.last_decision is not None and not bool(reset.all()):
            decision = merge_decisions(decision, self.last_decision, reset)
        self.last_decision = decision
        self.used, self.decided, self.no_state = decision.used, decision.decided, decision.no_state
        if decision.late is not None:
            self.late_count = self.late_count + decision.late
            self.late_states = self.late_states + decision.late
        if decision.skipped is not None:
            self.skipped_states = self.skipped_states + decision.skipped
        if decision.frozen is not None:
            self.frozen_steps = self.frozen_steps + decision.frozen
        return decision

    def read(self, ring: torch.Tensor, used: int | torch.Tensor) -> torch.Tensor:
        """A fresh copy of the entries at the used ticks (one slot if all envs share it).

        A copy, since the slot is overwritten in place ``window`` ticks later while rollouts
        may still hold the emitted tensor.
        """
        if isinstance(used, int):
            return ring[used % self.window].clone()
        return ring[used % self.window, self.rows]

    def used_values(self, decision: RuleStep) -> list[torch.Tensor]:
        """Each ring's entry for the used state: the delayed entries, then (if kept) its delay,
        reward, done flag and return. Reused copies where the rule reused a state (the ring slot may
        have been overwritten since), zeros (False) where nothing is usable."""
        rings = (
            self.states
            if not self.feedback
            else [*self.states, self.delays, self.rewards, self.dones, self.returns]
        )
        if decision.reused is not None and len(self.last_used) != len(rings):
            self.last_used = [torch.zeros_like(r[0]) for r in rings]
        values = []
        for index, ring in enumerate(rings):
            value = self.read(ring, decision.used)
            if decision.reused is not None:
                reused = _trailing_ones(decision.reused, value.ndim - 1)
                value = torch.where(reused, self.last_used[index], value)
                self.last_used[index] = value
            if decision.no_state is not None:
                nothing = _trailing_ones(decision.no_state, value.ndim - 1)
                value = (
                    value & ~nothing
                    if value.dtype == torch.bool
                    else torch.where(nothing, 0, value)
                )
            values.append(value)
        return values
