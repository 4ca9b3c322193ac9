"""The update a run's learner takes: one object per group of runs, chosen in one place.

[`update_for`][torchrl_delay.training.updates.update_for] picks it from what the agent declares:

- [`StackUpdate`][torchrl_delay.training.updates.StackUpdate], the agent's seed stack
  (``AlgoConfig.seed_stack``), for K runs in lockstep, and for one run where the stack is as fast
  there (``ParameterStack.single_seed``): the SAC family and BPQL at any K, ``fixed_alpha``
  included; DC/AC at K > 1.
- [`LossUpdate`][torchrl_delay.training.updates.LossUpdate], the learner's own losses (the
  default learner of any TorchRL loss): one run; DC/AC at one seed, where its stack is slower than
  its loss (``benchmarks/seed_throughput.py``), and every agent without a stack.

Either way each update samples the run's replay, steps the optimiser and the target updater and
returns the run's metrics: every scalar its losses return, averaged over the updates.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from contextlib import nullcontext

import torch

from torchrl_delay._torchrl import draws_like_random_sampler, random_indices, storage_leaves
from torchrl_delay.checks import ConfigError
from torchrl_delay.objectives.seed_stack import ParameterStack
from torchrl_delay.training.run import Run

__all__ = ["LossUpdate", "StackUpdate", "scalars", "stack_refusal", "update_for"]


def scalars(terms: Mapping[str, torch.Tensor]) -> dict[str, torch.Tensor]:
    """The one-element entries of a loss's output (``loss_*``, ``alpha``, ...), detached."""
    return {key: value.detach().reshape(()) for key, value in terms.items()
            if isinstance(value, torch.Tensor) and value.numel() == 1}


def stack_refusal(run: Run) -> str | None:
    """Why the run's updates cannot come from a seed stack (None: they can)."""
    if run.learner is None:
        return "it has no learner"
    if run.algo.seed_stack is None:
        return run.algo.unstacked
    return run.algo.seed_stack.refusal(run.loss)


def update_for(runs: Sequence[Run]) -> LossUpdate | StackUpdate:
    """The update of ``runs`` (one experiment's seeds, at one frame count): the agent's seed
    stack where it declares one that takes these runs, else the learner's own losses (one run
    only). An agent whose stack refuses its own loss is refused here, never moved onto another
    path."""
    stack = runs[0].algo.seed_stack
    if stack is not None and runs[0].learner is not None and (len(runs) > 1
                                                              or stack.single_seed):
        why = stack_refusal(runs[0])
        if why is not None:
            raise ConfigError(f"algo {runs[0].algo.name!r}: its seed stack cannot take its loss "
                              f"({why}); the agent's build and its seed stack disagree")
        return StackUpdate(runs)
    if len(runs) > 1:
        raise ConfigError(f"seeds: algo {runs[0].algo.name!r} runs one seed per process: "
                          f"{stack_refusal(runs[0])}; run its seeds separately")
    return LossUpdate(runs[0])


class LossUpdate:
    """One run's updates through its learner's losses: ``update_order: joint`` steps on the
    sum of the ``loss_*`` terms, ``sequential`` on the critic's terms and then on the actor's
    (BPQL's code's order); VDPO's KL burst where the learner has one."""

    def __init__(self, run: Run) -> None:
        self.run = run

    def close(self) -> None:
        """Nothing to copy back: the losses are the run's own."""

    def step(self, count: int) -> list[dict[str, float]]:
        run = self.run
        learner, every = run.learner, run.learner.periodic_every
        sequential = run.train.update_order == "sequential"
        totals: dict[str, torch.Tensor] = {}
        # the run's own stream where it keeps one (in a segment), else the global one
        with run.own_rng() if run.rng_state is not None else nullcontext():
            for done in range(1, count + 1):
                batch = run.buffer.sample()
                if sequential:
                    critic = learner.critic_losses(batch)
                    self._step(critic)
                    actor = learner.actor_losses(batch)
                    self._step(actor)
                    losses = {**critic, **actor}
                else:
                    losses = learner.losses(batch)
                    self._step(losses)
                if run.updater is not None:
                    run.updater.step()
                if every and (run.updates + done) % every == 0:  # VDPO's KL burst
                    for _ in range(every):
                        burst = learner.periodic_losses(run.buffer.sample())
                        self._step(burst)
                    losses = {**losses, **burst}
                for key, value in scalars(losses).items():
                    totals[key] = totals.get(key, 0.0) + value
        run.updates += count
        return [{key: float(value) / count for key, value in totals.items()}]

    def _step(self, losses: Mapping[str, torch.Tensor]) -> None:
        """One optimiser step on the sum of the ``loss_*`` terms.

        Adam skips the parameters the terms do not reach (their gradients stay None), so a
        step on some terms moves only the parameters they depend on.
        """
        terms = [value for key, value in losses.items() if key.startswith("loss_")
                 and isinstance(value, torch.Tensor) and value.requires_grad]
        if not terms:  # nothing to step this update (e.g. a delayed actor's off turn)
            return
        optimizer = self.run.optimizer
        optimizer.zero_grad(set_to_none=True)
        sum(terms).backward()
        optimizer.step()


class StackUpdate:
    """K runs' updates as one: their losses' parameters stacked on a leading seed dimension
    (the agent's ``seed_stack``), each seed on its own batch and noise, drawn from its own RNG
    stream in its single-seed order."""

    def __init__(self, runs: Sequence[Run]) -> None:
        train = runs[0].train
        self.runs = list(runs)
        self.stack: ParameterStack = runs[0].algo.seed_stack(
            [run.loss for run in runs], lr=train.lr, tau=train.tau,
            sequential=train.update_order == "sequential")
        self.stack.load([run.loss for run in runs], [run.optimizer for run in runs])

    def close(self) -> None:
        """The stack copied back into each run's loss and Adam (what its checkpoint holds)."""
        self.stack.store([run.loss for run in self.runs], [run.optimizer for run in self.runs])

    def step(self, count: int) -> list[dict[str, float]]:
        """``count`` stacked updates.

        From a flat uniform replay (the SAC family's) the indices are ``buffer.sample()``'s own
        draw (`random_indices`), and the batch is gathered from the storage's tensors key by
        key: 0.08 ms a seed against 0.25 ms for ``sample()`` at 256 transitions (measured
        here), the difference being TorchRL's per-call wrappers. Any other sampler (DC/AC's
        slices) is called as it is."""
        runs, stack = self.runs, self.stack
        device = runs[0].device
        action_size = runs[0].env.full_action_spec[runs[0].env.action_key].shape[-1]
        keys = stack.in_keys
        direct = all(draws_like_random_sampler(run.buffer) for run in runs)
        leaves = [storage_leaves(run.buffer, keys) for run in runs] if direct else None
        totals = {name: torch.zeros(len(runs), device=device) for name in stack.metrics}
        for _ in range(count):
            columns: list[list[torch.Tensor]] = [[] for _ in keys]
            noises = []
            for k, run in enumerate(runs):
                with run.own_rng():
                    if direct:
                        index = random_indices(run.buffer, run.train.batch_size)
                    else:
                        sample = run.buffer.sample()
                    noises.append(stack.draw_noise(run.train.batch_size, action_size, device))
                rows = ([leaf[index] for leaf in leaves[k]] if direct
                        else [sample.get(key) for key in keys])
                for column, row in zip(columns, rows, strict=True):
                    column.append(row)
            batch = {key: torch.stack(column) for key, column in zip(keys, columns, strict=True)}
            terms = stack.update(batch, torch.stack(noises, 1))
            for name in stack.metrics:
                totals[name] += terms[name]
        stack.sync_actors([run.loss for run in runs])
        for run in runs:
            run.updates += count
        means = {name: (totals[name] / count).tolist() for name in stack.metrics}
        return [{name: means[name][k] for name in stack.metrics} for k in range(len(runs))]
