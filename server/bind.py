"""Which addresses count as loopback, for the servers' refusal to listen elsewhere without a
token (the workbench drives the robots, the API starts runs and writes presets)."""

from __future__ import annotations

import ipaddress


def is_loopback(host: str) -> bool:
    """127.0.0.0/8, ::1 (bracketed or not) and `localhost`. Any other host name is not: what it
    resolves to can change after the check."""
    if host == "localhost":
        return True
    try:
        return ipaddress.ip_address(host.strip("[]")).is_loopback
    except ValueError:
        return False


def bracketed(host: str) -> str:
    """An IPv6 literal as it appears in a URL or a `Host` header: `[::1]`."""
    bare = host.strip("[]")
    return f"[{bare}]" if ":" in bare else bare


def loopback_hosts(host: str, port: int) -> frozenset[str]:
    """The `Host` header values (name:port, lower case) a server bound to loopback `host`:`port`
    answers to: its own address and `localhost`. Anything else reached it through a name that
    merely resolves to loopback — a page on another site doing DNS rebinding."""
    names = {bracketed(host).lower(), "localhost"}
    if host == "localhost":
        names |= {"127.0.0.1", "[::1]"}
    return frozenset(f"{n}:{port}" for n in names)


def host_allowed(host_header: str | None, allowed: frozenset[str] | None) -> bool:
    if allowed is None:
        return True
    host = (host_header or "").strip().lower()
    if host and ":" not in host.rsplit("]", 1)[-1]:
        host += ":80"  # a browser leaves out the default port
    return host in allowed


def origin_allowed(origin: str | None, allowed: frozenset[str] | None) -> bool:
    """A WebSocket handshake's `Origin`: absent (not a browser) or an http(s) origin whose
    host:port is one of `allowed`. A browser always sends it, so a page elsewhere cannot open a
    websocket to us."""
    if allowed is None or origin is None:
        return True
    scheme, sep, rest = origin.strip().lower().partition("://")
    if not sep or scheme not in ("http", "https"):
        return False
    netloc = rest.split("/", 1)[0]
    if ":" not in netloc.rsplit("]", 1)[-1]:
        netloc += ":443" if scheme == "https" else ":80"
    return netloc in allowed
