"""Pieces both delay transforms need: reset masks, seeded generators, default actions, and
the running state that travels with a transform (clone, state_dict, ``.to``)."""

from __future__ import annotations

import copy
import dataclasses
import hashlib
import numbers
import warnings
import weakref
from typing import Any, NoReturn

import torch
from tensordict import TensorDictBase
from tensordict.utils import NestedKey
from torchrl.data import Bounded, Unbounded
from torchrl.envs import EnvBase, TransformedEnv
from torchrl.envs.transforms import Compose, Transform

from torchrl_delay.transforms.rules import RuleStep

__all__ = [
    "SeededTransform",
    "action_bounds",
    "action_history_spec",
    "default_action",
    "delay_seed",
    "outside_env_error",
    "reset_rows_mask",
    "seeded_generator",
    "transforms_of",
    "warn_statistics_after",
    "write_executed_action",
]


def outside_env_error(transform: Transform) -> None:
    """Raises the one-line error of a delay transform used without an environment (on a lone
    tensordict, as a replay buffer's transform, or asked for its specs); nothing if it has one.
    """
    if transform.__dict__.get("_parent") is not None:  # the step's path: parent cached
        return
    if transform.parent is None:
        name = type(transform).__name__
        raise RuntimeError(
            f"{name} keeps a queue across an episode's steps, so it works inside an "
            f"environment only: TransformedEnv(env, {name}(...)), then reset it. Data a "
            "collector wrote from such an env already holds its entries; it cannot be "
            "applied to a lone tensordict or as a replay buffer's transform"
        )


def write_executed_action(action: torch.Tensor, executed: torch.Tensor, owner: str) -> None:
    """Writes ``executed`` into the policy's ``action`` tensor in place, so that the step's
    data (the collector's root ``action``, which the inverse pass's copy shares tensors with)
    says what the environment executed. A tensor that requires grad is written outside
    autograd (its warm-up rows have no x_t to learn from); an expanded view cannot be
    written, and is warned about: the root then holds the policy's action."""
    if action.stride().count(0) or not action.is_contiguous():
        warnings.warn(
            f"{owner}: the policy's action tensor is an expanded view and cannot be written "
            "in place, so the step's 'action' holds the policy's action where the warm-up "
            "action was executed: train through CausalWriter, or drop the transitions "
            "flagged delay_warmup", stacklevel=3)
        return
    action.data.copy_(executed)


#: TorchRL's transforms that fit statistics to the observations they see
STATISTICS_TRANSFORMS = ("ObservationNorm", "VecNorm", "VecNormV2")


def warn_statistics_after(transform: Transform) -> None:
    """Warns about a statistics-fitting transform after ``transform`` in its ``Compose``:
    it would fit the delayed outputs (warm-up zeros included) and leave the augmented state
    unnormalised. Before the delay, nearer the env, it fits the env's own states."""
    compose = transform.__dict__.get("_container")
    compose = compose() if compose is not None else None
    if not isinstance(compose, Compose):
        return
    after = list(compose.transforms)[list(compose.transforms).index(transform) + 1:]
    delayed = {str(key) for key in getattr(transform, "in_keys", [])}
    found = [type(t).__name__ for t in after if type(t).__name__ in STATISTICS_TRANSFORMS
             and delayed & {str(key) for key in getattr(t, "in_keys", None) or []}]
    if found:
        warnings.warn(
            f"{found[0]} comes after {type(transform).__name__}: it fits its statistics on "
            "the delayed outputs (the warm-up zeros included) and does not normalise "
            f"augmented_state; put it before the delay, nearer the environment: "
            f"Compose({found[0]}(...), {type(transform).__name__}(...))", stacklevel=4)


def delay_seed(seed: int, index: int) -> int:
    """The seed of the ``index``-th delay transform of an env seeded with ``seed``: a hash of
    both, so that the delay streams differ from each other and from the env's own."""
    text = f"{seed}/torchrl_delay/{index}"
    return int(hashlib.sha256(text.encode()).hexdigest()[:15], 16)


def transforms_of(env: EnvBase | None) -> list[Transform]:
    """Every transform of ``env``'s chain of ``TransformedEnv`` (Compose flattened), from
    the base env outwards, those of a ``SerialEnv``'s first worker included (its workers
    are built alike; a ``ParallelEnv``'s live in other processes and are not seen)."""
    found: list[Transform] = []

    def visit(transform) -> None:
        if isinstance(transform, Compose):
            for inner in transform.transforms:
                visit(inner)
        else:
            found.append(transform)

    chain = []
    while isinstance(env, TransformedEnv):
        chain.append(env.transform)
        env = env.base_env
    workers = env.__dict__.get("_envs") if env is not None else None
    if workers:  # a started SerialEnv
        found.extend(transforms_of(workers[0]))
    for transform in reversed(chain):
        visit(transform)
    return found


def _seeded_transforms(env: TransformedEnv) -> list:
    return [t for t in transforms_of(env) if isinstance(t, SeededTransform)]


def _seed_through(env: TransformedEnv) -> None:
    """Makes ``env.set_seed(seed)`` seed its delay transforms too (TorchRL's
    ``TransformedEnv.set_seed`` seeds the base env only), each with `delay_seed`."""
    if env.__dict__.get("_delay_seeding"):
        return
    seed_env = type(env).set_seed  # the class's method
    held = weakref.ref(env)  # no cycle: the env is freed as it would be without this

    def set_seed(seed: int | None = None, static_seed: bool = False) -> int | None:
        owner = held()
        following = seed_env(owner, seed, static_seed=static_seed)
        if seed is not None:
            for index, transform in enumerate(_seeded_transforms(owner)):
                transform.set_seed(delay_seed(seed, index))
        return following

    env.__dict__["set_seed"] = set_seed
    env.__dict__["_delay_seeding"] = True



def reset_rows_mask(
    tensordict: TensorDictBase | None, n_envs: int, device: torch.device, everything: bool,
    reset_key: NestedKey = "_reset",
) -> torch.Tensor:
    """Which environments a reset call resets, as a bool tensor of shape (n_envs,)."""
    mask = None if everything or tensordict is None else tensordict.get(reset_key, None)
    if mask is None:
        return torch.ones(n_envs, dtype=torch.bool, device=device)
    return mask.reshape(n_envs, -1).any(-1)


def seeded_generator(
    generator: torch.Generator | None, seed: int | None, device: torch.device
) -> torch.Generator:
    """``generator`` if it already lives on ``device``; else a new one seeded with ``seed``
    (a draw from torch's global generator when ``seed`` is None, so torch.manual_seed rules)."""
    if generator is not None and generator.device == torch.device(device):
        return generator
    if seed is None:
        seed = int(torch.randint(0, 2**62, (), dtype=torch.long))
    generator = torch.Generator(device=device)
    generator.manual_seed(seed)
    return generator


def action_bounds(action_spec, action_shape: torch.Size, device):
    """(low, high) of one environment's action, or (None, None) for an unbounded spec."""
    if not isinstance(action_spec, Bounded):
        return None, None
    low = action_spec.space.low.reshape(-1, *action_shape)[0].to(device)
    high = action_spec.space.high.reshape(-1, *action_shape)[0].to(device)
    return low, high


def check_seed(seed: object, name: str = "seed") -> int | None:
    """``seed`` as an int, or None (a draw from torch's global generator); refuses floats
    and booleans, naming ``name``."""
    if seed is None:
        return None
    if isinstance(seed, bool) or not isinstance(seed, numbers.Integral):
        raise ValueError(f"{name} must be None or an integer; got {seed!r} of type "
                         f"{type(seed).__name__}")
    return int(seed)


def default_action(action_spec, action_shape: torch.Size, device, value, name: str) -> torch.Tensor:
    """``value`` broadcast to one action, or zeros clipped into the bounds when it is None."""
    if value is None:
        action = torch.zeros(action_shape, dtype=action_spec.dtype, device=device)
        low, high = action_bounds(action_spec, action_shape, device)
        if low is not None:
            action = torch.maximum(torch.minimum(action, high), low)
        return action
    action = torch.as_tensor(value, dtype=action_spec.dtype, device=device)
    if action.is_floating_point() and not torch.isfinite(action).all():
        raise ValueError(f"{name} must be finite; got {value!r}")
    try:
        return action.expand(action_shape).clone()
    except RuntimeError as error:
        raise ValueError(
            f"{name} of shape {tuple(action.shape)} does not broadcast to the action shape "
            f"{tuple(action_shape)}; pass a scalar or a tensor of that shape"
        ) from error


def action_history_spec(action_spec, batch: torch.Size, length: int):
    """The spec of ``length`` past actions per environment: (*batch, length, *action)."""
    action_shape = action_spec.shape[len(batch) :]
    shape = (*batch, length, *action_shape)
    if isinstance(action_spec, Bounded):

        def widen(bound):
            return bound.unsqueeze(-len(action_shape) - 1).expand(shape).clone()

        return Bounded(
            widen(action_spec.space.low),
            widen(action_spec.space.high),
            shape=shape,
            dtype=action_spec.dtype,
            device=action_spec.device,
        )
    return Unbounded(shape=shape, dtype=action_spec.dtype, device=action_spec.device)


def _map_tensors(value: Any, fn) -> Any:
    """``value`` with ``fn`` applied to every tensor in it (lists, tuples, dicts, RuleSteps)."""
    if isinstance(value, torch.Tensor):
        return fn(value)
    if isinstance(value, list | tuple):
        return type(value)(_map_tensors(v, fn) for v in value)
    if isinstance(value, dict):
        return {k: _map_tensors(v, fn) for k, v in value.items()}
    if dataclasses.is_dataclass(value) and not isinstance(value, type):
        return dataclasses.replace(value, **{f.name: _map_tensors(getattr(value, f.name), fn)
                                             for f in dataclasses.fields(value)})
    return value


class SeededTransform(Transform):
    """A transform with its own seeded generator, acting on its parent's action.

    Its *running state* (the arrival queue, built at the first reset; the generator; the
    usage rule's per-environment memory) travels with it:

    - `clone` gives an independent copy: rolling the clone out leaves the original's
      queue, counters and generator where they were (TorchRL's ``Transform.clone`` copies
      attributes shallowly, which would share the queue);
    - ``state_dict()`` holds it under ``_extra_state`` as plain tensors and numbers, and
      ``load_state_dict`` restores it; on a transform not reset yet (a fresh env at a
      resume) it is applied at the first reset, once the queue exists, and that reset then
      counts as a later one (the in-flight states of the cut episode are counted as they
      would have been);
    - ``.to(device)`` moves every tensor of it. A generator cannot change device, so on a
      new device it is replaced by one seeded from a draw of the old.

    Examples:
        Both delay transforms are seeded transforms, and ``env.set_seed`` seeds them too, so
        one seed fixes the delays drawn:

        >>> from torchrl.envs import TransformedEnv
        >>> from torchrl_delay import DelayedAction, DelayedObservation, UniformDelay
        >>> from torchrl_delay.testing import StepIndexEnv
        >>> from torchrl_delay.transforms import SeededTransform
        >>> isinstance(DelayedAction(UniformDelay(0, 5)), SeededTransform)
        True
        >>> def drawn(seed):
        ...     delayed = DelayedObservation(UniformDelay(0, 5), info="drawn")
        ...     env = TransformedEnv(StepIndexEnv(), delayed)
        ...     env.set_seed(seed)
        ...     return env.rollout(8)["delay_drawn"].flatten().tolist()
        >>> drawn(1) == drawn(1), drawn(1) == drawn(2)
        (True, False)
    """

    _seed: int | None = None
    _generator: torch.Generator | None = None
    _ready: bool = False
    _queue: Any = None
    _restored: dict | None = None
    #: attributes holding the running state besides the queue and the generator
    _rule_attributes: tuple[str, ...] = ()

    # ----------------------------------------------------------------- an env's transform
    def set_container(self, container: Transform | EnvBase) -> None:
        super().set_container(container)
        env = container
        while isinstance(env, Transform):
            env = env.__dict__.get("_container")
            env = env() if env is not None else None
        if isinstance(env, TransformedEnv):
            _seed_through(env)

    def forward(self, tensordict: TensorDictBase) -> NoReturn:
        name = type(self).__name__
        raise NotImplementedError(
            f"{name} cannot be called on a tensordict by itself: it keeps a queue across an "
            f"episode's steps, so it works inside an environment only: TransformedEnv(env, "
            f"{name}(...)); data a collector wrote from such an env already holds its entries"
        )

    # ----------------------------------------------------------------- running state
    def _runtime(self) -> dict[str, Any]:
        names = ("_queue", "_generator", *self._rule_attributes)
        return {name: self.__dict__[name] for name in names if name in self.__dict__}

    def clone(self):
        duplicate = super().clone()
        # one memo: the copied queue keeps pointing at the copied generator, and the delay
        # process (configuration, no state) stays shared
        duplicate.__dict__.update(copy.deepcopy(self._runtime(), {id(self.delay): self.delay}))
        if self._restored is not None:
            duplicate._restored = copy.deepcopy(self._restored)
        return duplicate

    def get_extra_state(self) -> dict[str, Any]:
        """The running state, as plain values (a copy: later steps do not change it)."""
        if not self._ready:
            return {"ready": False} if self._restored is None else copy.deepcopy(self._restored)
        queue = {name: value for name, value in vars(self._queue).items()
                 if name not in ("delay", "generator")}
        if queue.get("last_decision") is not None:
            queue["last_decision"] = dataclasses.asdict(queue["last_decision"])
        rules = {name: vars(getattr(self, name)) for name in self._rule_attributes}
        return copy.deepcopy({"ready": True, "queue": queue, "rules": rules,
                              "generator": self._generator.get_state()})

    def set_extra_state(self, state: dict[str, Any]) -> None:
        if not state.get("ready"):
            self._restored = None
            return
        if self._ready:
            self._restore(state)
        else:  # the queue is built at the first reset, for the parent's batch
            self._restored = copy.deepcopy(state)

    def _restore(self, state: dict[str, Any]) -> None:
        queue = self._queue
        saved = copy.deepcopy(state["queue"])
        if saved["n_envs"] != queue.n_envs or saved["window"] != queue.window:
            raise ValueError(
                f"state_dict: a queue of {saved['n_envs']} environments and {saved['window']} "
                f"slots cannot be loaded into one of {queue.n_envs} and {queue.window}"
            )
        if saved.get("last_decision") is not None:
            saved["last_decision"] = RuleStep(**saved["last_decision"])
        vars(queue).update(saved)
        if state["generator"] is not None:
            self._generator.set_state(state["generator"])
        for name, attributes in state["rules"].items():
            vars(getattr(self, name)).update(copy.deepcopy(attributes))

    def _begin(self, tensordict_reset: TensorDictBase) -> bool:
        """Builds the queue at the first reset (or a new batch size), and applies a loaded
        state; returns whether this reset starts from nothing."""
        first = not self._ready or tensordict_reset.batch_size != self._batch_shape
        if first:
            self._allocate(tensordict_reset)
            if self._restored is not None:
                state, self._restored = self._restored, None
                self._restore(state)
                first = False
        return first

    def _apply(self, fn, recurse: bool = True):
        super()._apply(fn, recurse)
        if not self._ready:
            return self
        owners = [self._queue, *(getattr(self, n) for n in self._rule_attributes)]
        for owner in owners:
            for name, value in list(vars(owner).items()):
                if name not in ("delay", "generator"):
                    setattr(owner, name, _map_tensors(value, fn))
        for name, value in list(vars(self).items()):
            if isinstance(value, torch.Tensor):  # the constants built at allocation
                setattr(self, name, fn(value))
        device = self._queue.start.device
        if self._generator.device != device:
            seed = int(torch.randint(0, 2**62, (), generator=self._generator))
            self._generator = torch.Generator(device=device)
            self._generator.manual_seed(seed)
            self._queue.generator = self._generator
        return self

    def set_seed(self, seed: int) -> None:
        """Reseeds the transform's generator (takes effect immediately, and supersedes the
        generator of a loaded state not applied yet)."""
        self._seed = check_seed(seed)
        if self._generator is not None:
            self._generator.manual_seed(self._seed)
        if self._restored is not None:
            self._restored["generator"] = None

    def _action_spec(self):
        return self.parent.full_action_spec[self.parent.action_key]

    def _parent_keys(self) -> tuple[NestedKey, NestedKey]:
        """The parent env's reset key and its episode-end (``done``) key, as it names them."""
        parent = self.parent
        reset_keys = list(parent.reset_keys)
        dones = [key for key in parent.done_keys
                 if (key if isinstance(key, str) else key[-1]) == "done"]
        if len(reset_keys) != 1 or len(dones) != 1:
            raise ValueError(
                f"{type(self).__name__}: the parent env has reset keys {reset_keys} and done "
                f"keys {list(parent.done_keys)}; one reset key and one 'done' entry are "
                "supported (a single agent group)"
            )
        return reset_keys[0], dones[0]
