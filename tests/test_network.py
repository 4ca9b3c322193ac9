"""The live link: plant, delay proxy and LinkEnv over loopback UDP.

Deterministic tests run the plant and the proxy as threads in the stepped clock; the fault
tests run them as processes (``python -m``), killed and restarted as a user would. No test
asserts a wall-clock time; every loop is bounded in count, and every wait has a timeout.
"""

from __future__ import annotations

import csv
import json
import socket
import threading

import numpy as np
import pytest
import torch
from conftest import examples
from hypothesis import given, settings
from hypothesis import strategies as st
from torchrl.envs import DoubleToFloat, GymEnv, TransformedEnv

from torchrl_delay.delays import TraceDelay
from torchrl_delay.network import LinkDown, LinkEnv, PlantConfig, ProxyConfig, parse_delay
from torchrl_delay.network.launch import LocalLink, ThreadLink
from torchrl_delay.network.protocol import (
    Datagram,
    Flag,
    Kind,
    MalformedDatagram,
    decode,
    encode,
)
from torchrl_delay.network.sockets import LOOPBACK, bind_udp
from torchrl_delay.transforms import DelayedObservation

TASK = "InvertedPendulum-v5"
#: delays in ticks, walked once per generated state (s_0 of every episode included)
TRACE = [0, 3, 1, 5, 2, 4, 4, 0, 1, 5, 3, 2, 0, 0, 5, 1]
D = 5
INFO = ("warmup", "late_count", "used_step")


def simulated(rule: str, seed: int, trace: list[int] = TRACE) -> TransformedEnv:
    """The same task and the same delays, simulated by the transform."""
    env = TransformedEnv(GymEnv(TASK), DoubleToFloat())
    env.append_transform(DelayedObservation(
        TraceDelay(trace, max_delay=D), rule, late="reuse", info=INFO,
        **({"check_arrivals": True} if rule == "conservative" else {})))
    env.set_seed(seed)
    return env


def stepped_link(rule: str, seed: int, trace: list[int] = TRACE, **proxy
                 ) -> tuple[ThreadLink, LinkEnv]:
    link = ThreadLink(
        PlantConfig(TASK, to=("", 0), clock="stepped", seed=seed, idle_timeout=20),
        ProxyConfig(plant=("", 0), agent=("", 0), clock="stepped",
                    state_delay=TraceDelay(trace, max_delay=D), idle_timeout=20, **proxy))
    env = LinkEnv(TASK, link.link, D, rule, clock="stepped", port=link.agent_port, info=INFO,
                  dead_after=10.0)
    return link, env


def actions(steps: int) -> torch.Tensor:
    return torch.rand(steps, 1, generator=torch.Generator().manual_seed(7)) * 6 - 3


def roll(env, steps: int) -> list:
    """The outputs of ``steps`` steps under fixed actions, and of every reset between."""
    td = env.reset()
    outputs = [td.clone()]
    for action in actions(steps):
        td["action"] = action
        td = env.step(td)
        outputs.append(td["next"].clone())
        if td["next", "done"].item():
            td = env.reset()
            outputs.append(td.clone())
        else:
            td = td["next"].clone()
    return outputs


KEYS = {
    "conservative": ["observation", "action_history", "augmented_state", "delay_warmup",
                     "delay_late_count", "delay_used_step", "reward", "done", "terminated",
                     "truncated"],
}
KEYS["normal"] = KEYS["latest"] = [*KEYS["conservative"], "action_history_mask", "state_age"]


def assert_same_view(mine, theirs, keys, index) -> None:
    """Every key of ``keys`` the transform wrote (a reset writes no reward) equal, bitwise."""
    for key in keys:
        if key not in theirs:
            assert key not in mine, (index, key)
            continue
        assert torch.equal(mine[key], theirs[key].reshape(mine[key].shape)), (index, key)


# --------------------------------------------------------------------------- protocol
def test_a_datagram_round_trips_and_a_bad_one_is_refused_naming_why():
    state = Datagram(Kind.STATE, 3, 17, 120, 1.25, Flag.TERMINATED, -0.5, 16, np.arange(4.0))
    back = decode(encode(state))
    assert (back.kind, back.episode, back.step, back.tick, back.flags, back.applied) == (
        Kind.STATE, 3, 17, 120, Flag.TERMINATED, 16)
    assert back.reward == -0.5 and np.array_equal(back.values, np.arange(4.0))
    payload = encode(state)
    for bad, reason in [(payload[:10], "shorter"), (b"XX" + payload[2:], "magic"),
                        (payload[:2] + b"\x09" + payload[3:], "version"),
                        (payload[:3] + b"\x63" + payload[4:], "unknown kind"),
                        (payload[:-3], "truncated"), (payload + b"\0", "trailing")]:
        with pytest.raises(MalformedDatagram, match=reason):
            decode(bad)


def test_a_port_in_use_is_an_error_naming_the_port():
    holder = bind_udp(LOOPBACK, 0, "test")
    port = holder.getsockname()[1]
    try:
        with pytest.raises(OSError, match=f"plant port {port} on 127.0.0.1 is already in use"):
            bind_udp(LOOPBACK, port, "plant")
    finally:
        holder.close()


def test_bad_link_settings_name_their_argument():
    with pytest.raises(ValueError, match="rule: got 'freeze'"):
        LinkEnv(TASK, (LOOPBACK, 9), 5, "freeze")
    with pytest.raises(ValueError, match="info: \\['drawn'\\]"):
        LinkEnv(TASK, (LOOPBACK, 9), 5, info=("drawn",))
    with pytest.raises(ValueError, match=r"unit: 'ms' needs a wall clock"):
        ProxyConfig(plant=("", 0), agent=("", 0), clock="stepped", unit="ms")
    with pytest.raises(ValueError, match=r"drop: got 1\.5"):
        ProxyConfig(plant=("", 0), agent=("", 0), drop=1.5)
    with pytest.raises(ValueError, match="clock: got 'fast'"):
        PlantConfig(TASK, to=("", 0), clock="fast")
    with pytest.raises(ValueError, match="not KEY=VALUE"):
        parse_delay("uniform")


# --------------------------------------------------------------------------- equivalence
@pytest.mark.parametrize("rule", ["conservative", "normal", "latest"])
def test_the_link_gives_the_transforms_outputs_step_for_step(rule):
    """Stepped clock, delays in ticks from a trace: LinkEnv == DelayedObservation, every key
    of every step, across episode ends (the pendulum falls under these actions)."""
    steps = 150
    expected = roll(simulated(rule, seed=3), steps)
    link, env = stepped_link(rule, seed=3)
    try:
        got = roll(env, steps)
    finally:
        link.stop()
        env.close()
    assert len(got) == len(expected)
    episodes = sum(int(out["done"].item()) for out in expected)
    assert episodes >= 3  # several episode ends and resets are inside the comparison
    for index, (mine, theirs) in enumerate(zip(got, expected, strict=True)):
        assert_same_view(mine, theirs, KEYS[rule], index)
    assert env.accounts()["late"] == 0 and env.counts["link_timeouts"] == 0


@settings(max_examples=examples(8), deadline=None)
@given(trace=st.lists(st.integers(0, D), min_size=1, max_size=40),
       rule=st.sampled_from(["conservative", "normal", "latest"]), seed=st.integers(0, 99))
def test_the_link_equals_the_transform_on_random_delay_patterns(trace, rule, seed):
    """The same claim over random traces (bursts, reordering, several arrivals a tick)."""
    expected = roll(simulated(rule, seed, trace), 60)
    link, env = stepped_link(rule, seed, trace)
    try:
        got = roll(env, 60)
    finally:
        link.stop()
        env.close()
    assert len(got) == len(expected)
    for index, (mine, theirs) in enumerate(zip(got, expected, strict=True)):
        assert_same_view(mine, theirs, KEYS[rule], index)


def test_duplicated_datagrams_are_counted_and_change_nothing():
    """Duplicated states (the proxy's ``duplicate``), stale statuses (an old tick's clock
    message, as from the link) and the same sent from a foreign socket leave every output as
    the transform's."""
    steps = 80
    expected = roll(simulated("conservative", seed=4), steps)
    link, env = stepped_link("conservative", seed=4, duplicate=0.5)
    stale = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    original = env._advance

    def advance_after_a_stale_status(executed):
        old = Datagram(Kind.STATUS, 0, 0, 0, 0.0, Flag.RESET)
        env._inbox.append(old)  # as if the link had delivered it
        stale.sendto(encode(old), env.address)  # from another source: refused
        return original(executed)

    env._advance = advance_after_a_stale_status
    try:
        got = roll(env, steps)
    finally:
        stale.close()
        summaries = link.stop()
        env.close()
    for index, (mine, theirs) in enumerate(zip(got, expected, strict=True)):
        assert_same_view(mine, theirs, KEYS["conservative"], index)
    assert env.counts["duplicates"] > 0
    assert summaries["proxy"]["duplicated"] >= env.counts["duplicates"]
    assert env.counts["stale_statuses"] >= steps - 10  # all but those of episode 0's start
    assert env.counts["malformed"] >= steps - 10  # the foreign copies


# --------------------------------------------------------------------------- conservation
@pytest.mark.parametrize("rule", ["conservative", "normal", "latest"])
def test_every_state_sent_is_used_late_skipped_unused_or_pending(rule, tmp_path):
    record = tmp_path / "latencies.csv"
    link, env = stepped_link(rule, seed=5, drop=0.2, record=record)
    try:
        td = env.reset()
        for action in actions(200):
            td["action"] = action
            td = env.step(td)
            td = env.reset() if td["next", "done"].item() else td["next"].clone()
        accounts = env.accounts()
    finally:
        summaries = link.stop()
        env.close()
    plant, proxy = summaries["plant"], summaries["proxy"]
    assert proxy["states_dropped"] > 0
    assert accounts["generated"] == plant["states_sent"] == proxy["states"]
    assert (accounts["used"] + accounts["late"] + accounts["skipped"]
            + accounts["unused_at_episode_end"] + accounts["pending"]) == plant["states_sent"]
    # every delivered state arrived once, or came for a state already decided
    assert accounts["arrived"] + accounts["late_arrivals"] + accounts["other_episode"] == (
        proxy["delivered"])
    if rule == "latest":  # the dropped states are among the skipped ones (with overtaken ones)
        assert accounts["late"] == 0 and accounts["skipped"] > 0
    else:  # a dropped state never arrives: it is late when due, or was not due yet
        lost = accounts["late"] - accounts["late_arrivals"]
        assert 0 < lost <= proxy["states_dropped"] and accounts["skipped"] == 0
    # the proxy's record is a trace TraceDelay reads back: the ticks each state took
    rows = list(csv.DictReader(record.open()))
    assert len(rows) == proxy["delivered"]
    replay = TraceDelay.from_csv(record, column="ticks")
    assert replay.trace.tolist() == [int(r["ticks"]) for r in rows]
    drawn = [int(r["drawn"]) for r in rows]
    assert replay.trace.tolist() == drawn  # stepped: delivered with exactly the drawn delay


def test_malformed_datagrams_are_counted_and_dropped():
    link, env = stepped_link("conservative", seed=6)
    try:
        td = env.reset()
        junk = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        for target in (env.address, link.link, (LOOPBACK, link.plant.port)):
            junk.sendto(b"not a datagram", target)
        junk.sendto(encode(Datagram(Kind.TICK, 0, 0, 0, 0.0)), env.address)  # wrong way
        junk.close()
        for action in actions(10):
            td["action"] = action
            td = env.step(td)
            td = env.reset() if td["next", "done"].item() else td["next"].clone()
    finally:
        summaries = link.stop()
        env.close()
    assert env.counts["malformed"] == 2
    assert summaries["proxy"]["malformed"] == 1 and summaries["plant"]["malformed"] == 1


# --------------------------------------------------------------------------- processes
def step_many(env, td, steps):
    for action in actions(steps):
        td["action"] = action
        td = env.step(td)
        td = env.reset() if td["next", "done"].item() else td["next"].clone()
    return td


def test_a_killed_proxy_is_reported_and_the_agent_recovers_when_it_returns():
    plant = ["--env", TASK, "--clock", "realtime", "--period", "0.02", "--max-seconds", "120"]
    proxy = ["--state-delay", "kind=uniform,low=0,high=3", "--period", "0.02",
             "--max-seconds", "120"]
    with LocalLink(plant, proxy) as link:
        env = LinkEnv(TASK, link.link, 3, "conservative", period=0.02, port=link.agent_port,
                      dead_after=60.0)
        try:
            td = step_many(env, env.reset(), 40)
            before = env.accounts()
            assert before["used"] > 0
            link.kill("proxy")
            td = step_many(env, td, 30)
            down = env.accounts()
            assert env.counts["link_timeouts"] >= 30  # nothing came through
            assert down["late"] > before["late"]  # due states missing: the fallback acted
            # the agent goes on acting while the proxy restarts (seconds: it imports torch)
            restart = threading.Thread(target=link.start_proxy)
            restart.start()
            for _ in range(2000):  # at most 2000 steps, about 40 s
                td = step_many(env, td, 1)
                if not restart.is_alive() and env.accounts()["used"] > down["used"] + 20:
                    break
            restart.join(60)
            after = env.accounts()
        finally:
            env.close()
    assert after["used"] > down["used"] + 20  # states flow again


def test_a_killed_plant_is_a_clear_error_after_the_timeout():
    plant = ["--env", TASK, "--clock", "realtime", "--period", "0.02", "--max-seconds", "120"]
    with LocalLink(plant, use_proxy=False) as link:
        env = LinkEnv(TASK, link.link, 3, "conservative", period=0.02, port=link.agent_port,
                      dead_after=1.0)
        try:
            td = step_many(env, env.reset(), 10)
            link.kill("plant")
            with pytest.raises(LinkDown, match="no STATUS from the plant for"):
                step_many(env, td, 500)
        finally:
            env.close()


def test_real_time_counts_add_up(tmp_path):
    """Real time (20 ms period), 5% drops: the agent's counts agree with what the plant sent
    and the proxy delivered (both run before the agent joins and after it stops, hence <=)."""
    plant = ["--env", TASK, "--clock", "realtime", "--period", "0.02", "--max-seconds", "60",
             "--summary", tmp_path / "plant.json"]
    proxy = ["--state-delay", "kind=uniform,low=0,high=4", "--period", "0.02",
             "--max-seconds", "60", "--drop", "0.05", "--summary", tmp_path / "proxy.json"]
    with LocalLink([str(a) for a in plant], [str(a) for a in proxy]) as link:
        env = LinkEnv(TASK, link.link, 4, "conservative", period=0.02, port=link.agent_port,
                      record_arrivals=True)
        try:
            step_many(env, env.reset(), 150)
            accounts = env.accounts()
        finally:
            env.close()
    sent = json.loads((tmp_path / "plant.json").read_text())["states_sent"]
    relayed = json.loads((tmp_path / "proxy.json").read_text())
    assert len(env.reaction_times) == 150 and min(env.reaction_times) >= 0  # one a step
    assert accounts["used"] > 0 and accounts["generated"] <= sent
    received = (accounts["arrived"] + accounts["late_arrivals"] + accounts["other_episode"]
                + accounts["duplicates"])
    assert received <= relayed["delivered"] and relayed["states"] <= sent
    assert accounts["late"] - accounts["late_arrivals"] <= relayed["states_dropped"]
    assert len(env.arrivals) == accounts["arrived"]
    # every arrival that counted was at most Δ late (a later one is a late arrival)
    assert all(0 <= arrival - generated <= 4 for _, _, generated, arrival in env.arrivals)


# --------------------------------------------------------------------------- trained policies
def composed(*overrides: str) -> dict:
    from hydra import compose, initialize_config_dir
    from omegaconf import OmegaConf

    import torchrl_delay.training  # noqa: F401  (registers the config schemas)

    root = __import__("pathlib").Path(__file__).resolve().parents[1]
    with initialize_config_dir(str(root / "configs"), version_base="1.3"):
        return OmegaConf.to_container(compose("train", overrides=list(overrides)), resolve=True)


@pytest.mark.parametrize("algo", ["conservative_bpql", "normal_bpql"])
def test_a_policy_built_for_simulation_acts_on_the_link_unchanged(algo):
    """The simulated env's and the link env's specs agree on every key the policy reads, and
    the policy (which reads no true state) acts on the link."""
    from torchrl_delay import check_policy_keys
    from torchrl_delay.network.agent import link_env_for
    from torchrl_delay.training.builders import make_env, make_learner
    from torchrl_delay.training.config import validate

    cfg = composed(f"algo={algo}", "hidden=[8]", "delay.high=3")
    spec = validate(cfg)
    sim = make_env(spec, 0)
    policy = make_learner(spec, sim).policy
    link = ThreadLink(PlantConfig(TASK, to=("", 0), clock="stepped", idle_timeout=20),
                      ProxyConfig(plant=("", 0), agent=("", 0), clock="stepped",
                                  state_delay=parse_delay("kind=uniform,low=0,high=3"),
                                  idle_timeout=20))
    env = link_env_for(spec, link.link, clock="stepped", port=link.agent_port)
    try:
        keys = check_policy_keys(policy, sim)
        for key in keys:
            assert env.observation_spec[key] == sim.observation_spec[key], key
        rollout = env.rollout(30, policy, break_when_any_done=False)
    finally:
        link.stop()
        env.close()
    assert rollout["next", "reward"].shape == (30, 1)
    assert rollout["augmented_state"].shape == (30, 4 + 3)


def test_a_view_a_link_cannot_give_is_refused_naming_the_key():
    from torchrl_delay.network.agent import link_rule
    from torchrl_delay.training.config import validate

    cfg = composed("algo=dcac", "delay.low=1")
    with pytest.raises(ValueError, match=r"algo\.learner: 'dcac'"):
        link_rule(validate(cfg))
    cfg = composed("algo=freeze_bpql")
    with pytest.raises(ValueError, match=r"algo\.view: 'freeze'"):
        link_rule(validate(cfg))


@pytest.mark.parametrize("collect_garbage", [False, True])
def test_the_link_env_freezes_the_collector_only_when_asked(collect_garbage):
    """gc.freeze() is process-wide: a library env leaves it alone unless told (the demo)."""
    import gc

    link = ThreadLink(PlantConfig(TASK, to=("", 0), clock="stepped", seed=0, idle_timeout=20))
    env = LinkEnv(TASK, link.link, D, clock="stepped", port=link.agent_port, dead_after=10.0,
                  collect_garbage=collect_garbage)
    gc.unfreeze()
    try:
        env.reset()
        assert (gc.get_freeze_count() > 0) == collect_garbage
    finally:
        gc.unfreeze()
        env.close()
        link.stop()
