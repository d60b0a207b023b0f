"""Where the page is served: the host checked, a free port chosen, the addresses to open.

viser retries *any* failure to bind on the next port, endlessly (and then waits forever), so a
host this machine does not have would hang the app with no word. :func:`check_serve` resolves
the host (bounded in time), then binds a test socket on each of its addresses, as the server
will: a bad host is one clear line at once, a port in use moves to the next free one.
"""

from __future__ import annotations

import errno
import socket
from dataclasses import dataclass

from .bounded import bounded

#: hosts that mean "every interface of this machine"
ANY_HOSTS = ("0.0.0.0", "", "::")


class ServeError(Exception):
    """The page cannot be served as asked; ``str()`` is one line for the user."""


@dataclass(frozen=True)
class ServeAddress:
    """A host and port the page can be served on, and the addresses to open it at."""

    host: str
    port: int
    #: ``http://...`` addresses: this machine's first, then (for 0.0.0.0) its other interfaces
    urls: tuple[str, ...]


def _resolve(host: str, port: int, timeout: float) -> list[tuple]:
    def lookup():
        try:
            return socket.getaddrinfo(host or None, port, type=socket.SOCK_STREAM, flags=socket.AI_PASSIVE)
        except socket.gaierror as e:
            raise ServeError(f"{host}: not a known host name or address ({e.strerror})") from None

    return bounded(lookup, timeout, f"looking up {host}", ServeError)


def _try_bind(infos: list[tuple], port: int) -> None:
    """Bind (and release) a listening socket on every address, as asyncio's server does."""
    for family, socktype, proto, _, sockaddr in infos:
        with socket.socket(family, socktype, proto) as s:
            s.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)
            if family == socket.AF_INET6 and hasattr(socket, "IPPROTO_IPV6"):
                s.setsockopt(socket.IPPROTO_IPV6, socket.IPV6_V6ONLY, 1)
            s.bind((sockaddr[0], port, *sockaddr[2:]))


def check_serve(host: str, port: int, tries: int = 20, timeout: float = 3.0) -> ServeAddress:
    """The address to serve on: ``host`` checked, ``port`` or the next free one.

    Parameters
    ----------
    host, port : as given by the user.
    tries : ports tried from ``port`` on, when it is in use.
    timeout : seconds allowed to resolve ``host``.

    Raises
    ------
    ServeError
        The host does not resolve or is not an address of this machine, binding is not
        permitted, or ``tries`` ports in a row are in use.
    """
    infos = _resolve(host, port, timeout)
    for p in range(port, min(port + tries, 65536)):
        try:
            _try_bind(infos, p)
        except OSError as e:
            if e.errno == errno.EADDRINUSE:
                continue
            if e.errno == errno.EADDRNOTAVAIL:
                raise ServeError(f"{host}: not an address of this machine ({e.strerror})") from None
            if e.errno == errno.EACCES:
                raise ServeError(f"{host}:{p}: permission denied (ports below 1024 need root)") from None
            raise ServeError(f"{host}:{p}: cannot listen there ({e.strerror or e})") from None
        return ServeAddress(host, p, page_urls(host, p))
    raise ServeError(f"{host}: ports {port} to {p} are all in use; choose another with --port")


def free_port(host: str = "127.0.0.1") -> int:
    """A port nothing listens on at ``host`` now (the OS's choice), for tools and tests."""
    with socket.socket() as s:
        s.bind((host, 0))
        return s.getsockname()[1]


def page_urls(host: str, port: int) -> tuple[str, ...]:
    """The addresses a browser opens the page at: this machine's first; for a host meaning every
    interface, also each IPv4 address of this machine."""
    if host not in ANY_HOSTS:
        shown = f"[{host}]" if ":" in host else host
        return (f"http://{shown}:{port}",)
    others = [a for a in local_ipv4_addresses() if not a.startswith("127.")]
    return tuple(f"http://{a}:{port}" for a in ["127.0.0.1", *others])


def local_ipv4_addresses() -> list[str]:
    """The IPv4 addresses of this machine's interfaces (Linux: from the kernel, no traffic);
    elsewhere those its host name resolves to."""
    found: list[str] = []
    try:
        import fcntl
        import struct

        siocgifaddr = 0x8915
        with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
            for _, name in socket.if_nameindex():
                try:
                    res = fcntl.ioctl(s.fileno(), siocgifaddr, struct.pack("256s", name.encode()[:15]))
                except OSError:
                    continue                       # an interface without an IPv4 address
                found.append(socket.inet_ntoa(res[20:24]))
    except (ImportError, OSError, AttributeError):
        pass
    if not found:
        try:
            found = socket.gethostbyname_ex(socket.gethostname())[2]
        except OSError:
            found = []
    return list(dict.fromkeys(found))
