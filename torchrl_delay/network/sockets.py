"""UDP endpoints: binding with a clear error, and bounded receiving."""

from __future__ import annotations

import errno
import functools
import select
import socket
import time

__all__ = ["LOOPBACK", "Address", "bind_udp", "check_resolvable", "free_port", "parse_address",
           "receive", "resolve", "send"]

#: the default host of every endpoint; any other address must be given by the user
LOOPBACK = "127.0.0.1"
Address = tuple[str, int]
#: receive buffer asked of the kernel: a burst of released states must not overflow it
RECEIVE_BUFFER = 1 << 21


def parse_address(text: object, what: str) -> Address:
    """``HOST:PORT`` (``[::1]:PORT`` for IPv6), or a (host, port) pair, as a (host, port)
    pair with a port in 1..65535; ``what`` names the argument in the error."""
    if isinstance(text, tuple) and len(text) == 2:
        host, port = text
        if isinstance(host, str) and isinstance(port, int) and not isinstance(port, bool) \
                and 1 <= port <= 65535:
            return host, port
        raise ValueError(f"{what}: got {text!r}; allowed: (host, port) with a port in 1..65535")
    if not isinstance(text, str):
        raise ValueError(f"{what}: got {text!r}; allowed: HOST:PORT or (host, port)")
    host, sep, port = text.rpartition(":")
    if not sep or not host or not port.isdigit() or not 1 <= int(port) <= 65535:
        raise ValueError(f"{what}: got {text!r}; allowed: HOST:PORT with a port in 1..65535, "
                         "e.g. 127.0.0.1:5600")
    return host.strip("[]"), int(port)


@functools.lru_cache(maxsize=256)
def resolve(address: Address) -> Address:
    """``address`` with its host as the IP a datagram from it carries (``localhost`` ->
    ``127.0.0.1``), to compare with a datagram's source."""
    host, port = address
    try:
        info = socket.getaddrinfo(host, port, type=socket.SOCK_DGRAM)
    except OSError:
        return address
    return info[0][4][0], port


def check_resolvable(address: Address, what: str) -> None:
    """Refuses an address whose host name does not resolve (every datagram sent to it would
    fail in silence); ``what`` names the argument."""
    host, port = address
    try:
        socket.getaddrinfo(host, port, type=socket.SOCK_DGRAM)
    except OSError as error:
        raise ValueError(f"{what}: got {host}:{port}, whose host does not resolve "
                         f"({error.strerror or error}); allowed: an IP address or a known "
                         "host name") from None


def bind_udp(host: str, port: int, role: str) -> socket.socket:
    """A non-blocking UDP socket bound to (host, port); ``role`` names it in errors."""
    if not isinstance(port, int) or not 0 <= port <= 65535:
        raise ValueError(f"{role} port: got {port!r}; allowed: an integer in 0..65535")
    family = socket.AF_INET6 if ":" in host else socket.AF_INET
    sock = socket.socket(family, socket.SOCK_DGRAM)
    try:
        sock.setsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF, RECEIVE_BUFFER)
        sock.bind((host, port))
    except OSError as error:
        sock.close()
        if error.errno == errno.EADDRINUSE:
            raise OSError(errno.EADDRINUSE, f"{role} port {port} on {host} is already in use; "
                          "pick another port (0 lets the system choose)") from None
        raise OSError(error.errno, f"{role}: cannot bind {host}:{port}: {error.strerror}"
                      ) from None
    sock.setblocking(False)
    return sock


def free_port(host: str = LOOPBACK) -> int:
    """A port the system reports free now (for tests and the demo's defaults)."""
    with socket.socket(socket.AF_INET6 if ":" in host else socket.AF_INET,
                       socket.SOCK_DGRAM) as sock:
        sock.bind((host, 0))
        return sock.getsockname()[1]


def receive(sock: socket.socket, timeout: float) -> list[tuple[bytes, Address]]:
    """Every datagram waiting, after waiting at most ``timeout`` s for the first."""
    deadline = time.monotonic() + max(timeout, 0.0)
    while True:
        ready, _, _ = select.select([sock], [], [], max(deadline - time.monotonic(), 0.0))
        if ready:
            break
        if time.monotonic() >= deadline:
            return []
    received = []
    while True:
        try:
            payload, source = sock.recvfrom(65536)
        except (BlockingIOError, InterruptedError):
            return received
        except ConnectionRefusedError:  # an ICMP error of an earlier send: the peer is down
            continue
        received.append((payload, source[:2]))


def send(sock: socket.socket, payload: bytes, address: Address) -> bool:
    """Sends one datagram; ``False`` where the peer is unreachable (a dead proxy)."""
    try:
        sock.sendto(payload, address)
    except (ConnectionRefusedError, BlockingIOError, OSError):
        return False
    return True
