"""The train recipe's ``action_delay``: random action delays under the observation delay,
nearer the environment (the order that keeps the sent actions in x_t), checked once."""

from __future__ import annotations

import json

import pytest

from tests.test_records import _cfg
from torchrl_delay.training import ConfigError, train, validate
from torchrl_delay.training.builders import make_env
from torchrl_delay.transforms import DelayedAction, DelayedObservation
from torchrl_delay.transforms._common import transforms_of


def test_an_action_delay_goes_before_the_observation_delay_and_trains(tmp_path):
    cfg = _cfg(f"run_dir={tmp_path / 'run'}", "+action_delay={kind:uniform,low:0,high:2}")
    env = make_env(validate(cfg), seed=0)
    kinds = [type(t) for t in transforms_of(env) if type(t) in (DelayedAction,
                                                                DelayedObservation)]
    assert kinds == [DelayedAction, DelayedObservation]
    assert env.rollout(5)["next", "actuator_action"].shape == (5, 1)
    summary = train(cfg)
    assert summary["finished"] and summary["updates"] > 0
    recorded = json.loads((tmp_path / "run" / "config.json").read_text())["action_delay"]
    assert recorded == {"kind": "uniform", "low": 0, "high": 2}


@pytest.mark.parametrize(("value", "message"), [
    ("{kind:uniform,low:3,high:2}", r"action_delay.low: got 3; allowed: an integer <= "
                                    r"action_delay.high \(2\)"),
    ("{kind:foo}", r"action_delay.kind: got 'foo'; allowed: none, constant"),
    ("3", r"action_delay: got 3; allowed: null, or a delay process's values"),
])
def test_a_bad_action_delay_is_one_line_naming_it(tmp_path, value, message):
    with pytest.raises(ConfigError, match=message):
        validate(_cfg(f"run_dir={tmp_path / 'run'}", f"+action_delay={value}"))
