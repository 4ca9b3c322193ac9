"""The live link under hostile datagrams, on 127.0.0.1 only: the plant, the proxy and the
agent each keep running, count what they refuse as malformed, and write their summaries.
Every loop is bounded in count and every wait has a timeout."""

from __future__ import annotations

import json
import math
import signal
import socket
import subprocess
import sys
import threading
import time

import numpy as np
import pytest
from test_network import KEYS, TASK, assert_same_view, roll, simulated, stepped_link

from torchrl_delay.network import Plant, PlantConfig
from torchrl_delay.network import link_env as link_env_module
from torchrl_delay.network.protocol import Datagram, Flag, Kind, decode, encode
from torchrl_delay.network.sockets import LOOPBACK, parse_address

U32, U64 = 2**32 - 1, 2**64 - 1


def _socket() -> socket.socket:
    sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    sock.bind((LOOPBACK, 0))
    sock.settimeout(5.0)
    return sock


def _statuses(sock: socket.socket, until_tick: int) -> list[Datagram]:
    """The plant's statuses up to ``until_tick`` (bounded by the socket's timeout)."""
    seen = []
    for _ in range(10_000):
        message = decode(sock.recvfrom(65536)[0])
        if message.kind is Kind.STATUS:
            seen.append(message)
            if message.tick >= until_tick:
                return seen
    raise AssertionError("the plant never reached the tick")


def test_the_plant_refuses_implausible_actions_and_ticks_and_keeps_stepping(tmp_path):
    agent, foreign = _socket(), _socket()
    summary = tmp_path / "plant.json"
    plant = Plant(PlantConfig(TASK, to=agent.getsockname(), clock="stepped", idle_timeout=10,
                              summary=summary))
    thread = threading.Thread(target=plant.run, daemon=True)
    thread.start()
    address = (LOOPBACK, plant.port)
    try:
        agent.sendto(encode(Datagram(Kind.TICK, 0, 0, 1, 0.0)), address)
        _statuses(agent, 1)
        hostile = [
            Datagram(Kind.ACTION, 0, 2**31, 0, 0.0, values=np.zeros(1)),  # beyond i32
            Datagram(Kind.ACTION, 0, 2**31 - 1, 0, 0.0, values=np.zeros(1)),  # would pin
            Datagram(Kind.ACTION, 0, 1, 0, 0.0, values=np.array([math.nan])),
            Datagram(Kind.ACTION, 0, 1, 0, 0.0, values=np.array([math.inf])),
            Datagram(Kind.TICK, 0, 0, 2**63, 0.0),  # would run flat out
            Datagram(Kind.TICK, 0, 0, U64, 0.0),
        ]
        for message in hostile:
            agent.sendto(encode(message), address)
        foreign.sendto(encode(Datagram(Kind.TICK, 0, 0, 2, 0.0)), address)  # not the peer
        agent.sendto(encode(Datagram(Kind.ACTION, 0, 1, 0, 0.0, values=np.ones(1))), address)
        agent.sendto(encode(Datagram(Kind.TICK, 0, 0, 3, 0.0)), address)
        statuses = _statuses(agent, 3)
        assert statuses[-1].tick == 3 and statuses[-1].applied == 1  # the real action
        assert max(s.tick for s in statuses) == 3  # no jump
    finally:
        plant.stop()
        thread.join(10)
        plant.close()
        agent.close()
        foreign.close()
    assert not thread.is_alive()
    written = json.loads(summary.read_text())
    assert written["malformed"] == len(hostile) + 1 and written["ticks"] == 4


def test_a_huge_tick_leaves_the_plant_process_bounded_by_max_seconds(tmp_path):
    agent = _socket()
    summary = tmp_path / "plant.json"
    process = subprocess.Popen(
        [sys.executable, "-m", "torchrl_delay.network.plant", "--env", TASK, "--to",
         f"{LOOPBACK}:{agent.getsockname()[1]}", "--clock", "stepped", "--max-seconds", "3",
         "--summary", str(summary)], stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    try:
        port = json.loads(process.stdout.readline())["port"]
        agent.sendto(encode(Datagram(Kind.TICK, 0, 0, 2**63, 0.0)), (LOOPBACK, port))
        assert process.wait(timeout=30) == 0
    finally:
        process.kill()
        agent.close()
    assert json.loads(summary.read_text())["malformed"] == 1
    assert "RuntimeWarning" not in process.stderr.read()


def test_the_agent_refuses_forged_statuses_and_states_from_its_peer(monkeypatch):
    """Forged datagrams as if from the proxy itself (a spoofed source): a status far ahead,
    one of episode 2**32 - 1, a state far ahead. The outputs stay the transform's, no clock
    slips, nothing is "stale", and each forgery is counted."""
    steps = 60
    expected = roll(simulated("conservative", seed=4), steps)
    link, env = stepped_link("conservative", seed=4)
    real_receive = link_env_module.receive
    forged = [Datagram(Kind.STATUS, 0, 0, 2**62, 0.0),
              Datagram(Kind.STATUS, U32, 0, 5, 0.0, Flag.RESET),
              Datagram(Kind.STATE, 0, 3, 2**40, 0.0, values=np.zeros(4))]
    injected = 0

    def receive_with_forgeries(sock, timeout):
        nonlocal injected
        received = real_receive(sock, timeout)
        if received and env.last_status is not None:
            injected += len(forged)
            return [(encode(m), env.link) for m in forged] + received
        return received

    monkeypatch.setattr(link_env_module, "receive", receive_with_forgeries)
    try:
        got = roll(env, steps)
    finally:
        link.stop()
        env.close()
    for index, (mine, theirs) in enumerate(zip(got, expected, strict=True)):
        assert_same_view(mine, theirs, KEYS["conservative"], index)
    assert injected > 0 and env.counts["malformed"] == injected
    assert env.counts["clock_slips"] == 0 and env.counts["stale_statuses"] == 0


def test_the_proxy_relays_control_datagrams_only_from_the_plant_and_the_agent(tmp_path):
    plant, agent, stranger = _socket(), _socket(), _socket()
    summary, record = tmp_path / "proxy.json", tmp_path / "record.csv"
    process = subprocess.Popen(
        [sys.executable, "-m", "torchrl_delay.network.proxy", "--plant",
         f"{LOOPBACK}:{plant.getsockname()[1]}", "--agent",
         f"{LOOPBACK}:{agent.getsockname()[1]}", "--summary", str(summary), "--record",
         str(record), "--max-seconds", "60"],
        stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    try:
        port = json.loads(process.stdout.readline())["port"]
        proxy = (LOOPBACK, port)
        assert record.exists() and summary.exists()  # opened at start
        stranger.sendto(encode(Datagram(Kind.STATUS, 0, 0, 2**62, 0.0)), proxy)
        stranger.sendto(encode(Datagram(Kind.TICK, 0, 0, 9, 0.0)), proxy)
        plant.sendto(encode(Datagram(Kind.TICK, 0, 0, 9, 0.0)), proxy)  # an agent's kind
        plant.sendto(encode(Datagram(Kind.STATUS, 0, 0, 1, 0.0)), proxy)
        agent.settimeout(5.0)
        relayed = decode(agent.recvfrom(65536)[0])
        assert relayed.kind is Kind.STATUS and relayed.tick == 1
        time.sleep(0.2)
        process.send_signal(signal.SIGINT)  # Ctrl-C: the record and the summary are written
        assert process.wait(timeout=30) == 0
    finally:
        process.kill()
        for sock in (plant, agent, stranger):
            sock.close()
    written = json.loads(summary.read_text())
    assert written["malformed"] == 3 and written["control"] == 1
    assert record.read_text().startswith("episode,step,tick")


@pytest.mark.parametrize(("args", "message"), [
    (["-m", "torchrl_delay.network.plant", "--env", TASK, "--to", "127.0.0.1:70000"],
     "--to: got '127.0.0.1:70000'; allowed: HOST:PORT with a port in 1..65535"),
    (["-m", "torchrl_delay.network.proxy", "--plant", "127.0.0.1:5000", "--agent",
      "127.0.0.1:5001", "--max-seconds", "0"], "max_seconds: got 0.0; allowed: seconds > 0"),
    (["-m", "torchrl_delay.network.proxy", "--plant", "127.0.0.1:5000", "--agent",
      "127.0.0.1:5001", "--idle-timeout", "-1"], "idle_timeout: got -1.0"),
    (["-m", "torchrl_delay.network.proxy", "--plant", "127.0.0.1:5000", "--agent",
      "127.0.0.1:5001", "--action-delay", "kind=uniform,low=3,high=1"],
     "--action-delay: delay.low: got 3"),
    (["-m", "torchrl_delay.network.proxy", "--plant", "127.0.0.1:5000", "--agent",
      "127.0.0.1:5001", "--record", "/nonexistent/dir/r.csv"], "record: cannot write"),
])
def test_bad_plant_and_proxy_arguments_are_one_line(args, message):
    out = subprocess.run([sys.executable, *args], capture_output=True, text=True, timeout=60)
    assert out.returncode == 2 and message in out.stderr, out.stderr
    assert "Traceback" not in out.stderr and "RuntimeWarning" not in out.stderr


def test_a_link_given_as_text_is_parsed_and_bad_settings_are_refused():
    from torchrl_delay.network import LinkEnv

    assert parse_address("127.0.0.1:5990", "link") == ("127.0.0.1", 5990)
    with pytest.raises(ValueError, match=r"link: got '127.0.0.1:70000'"):
        LinkEnv(TASK, "127.0.0.1:70000", 3)
    with pytest.raises(ValueError, match=r"grace: got -1; allowed: seconds > 0"):
        LinkEnv(TASK, "127.0.0.1:5990", 3, grace=-1)
    env = LinkEnv(TASK, "127.0.0.1:5990", 3)
    try:
        assert env.link == ("127.0.0.1", 5990)
    finally:
        env.close()


def test_a_chatty_child_never_blocks_on_a_full_pipe(tmp_path):
    """Far more than a pipe's 64 KiB on both streams after it is ready: it still runs to its
    end, and the last lines are kept."""
    from torchrl_delay.network.launch import start_child

    done = tmp_path / "done"
    script = ("import sys; print('{}', flush=True)\n"
              "for i in range(4000):\n"
              "    print('x' * 60, i); print('y' * 60, i, file=sys.stderr)\n"
              f"open({str(done)!r}, 'w').close()\n")
    process = start_child([sys.executable, "-c", script], "chatty", timeout=60)
    assert process.wait(timeout=60) == 0 and done.exists()
    deadline = time.monotonic() + 10
    while not process.tail["stderr"] or "3999" not in process.tail["stderr"][-1]:
        assert time.monotonic() < deadline
        time.sleep(0.01)
    assert "3999" in process.tail["stdout"][-1]


def test_the_configs_are_built_from_every_option_of_their_command_lines():
    """Each config field comes from the option of its name (no positional list to drift)."""
    from torchrl_delay.network import plant, proxy

    args = plant.arguments().parse_args(
        ["--env", TASK, "--to", "127.0.0.1:5000", "--max-ticks", "77", "--seed", "3",
         "--idle-timeout", "4.5", "--clock", "stepped"])
    config = plant.PlantConfig.from_namespace(args, env_id=args.env)
    assert (config.env_id, config.to, config.max_ticks, config.seed, config.idle_timeout,
            config.clock) == (TASK, ("127.0.0.1", 5000), 77, 3, 4.5, "stepped")
    args = proxy.arguments().parse_args(
        ["--plant", "127.0.0.1:5000", "--agent", "127.0.0.1:5001", "--drop", "0.25",
         "--duplicate", "0.125", "--max-seconds", "9", "--unit", "ms"])
    config = proxy.ProxyConfig.from_namespace(args, state_delay=None, action_delay=None)
    assert (config.agent, config.drop, config.duplicate, config.max_seconds, config.unit) == (
        ("127.0.0.1", 5001), 0.25, 0.125, 9.0, "ms")
