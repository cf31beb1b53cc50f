"""Zenoh sessions for the runtime: loopback by default, multicast scouting off, bounded close."""

from __future__ import annotations

import json
import socket
import threading

from hiform.errors import HiformError

__all__ = ["free_port", "open_session", "close_session", "ZenohError"]


class ZenohError(HiformError):
    """A Zenoh session could not be opened (endpoint unreachable, port in use)."""


def free_port() -> int:
    """A TCP port free on 127.0.0.1 now."""
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def open_session(mode: str, *, listen: str | None = None, connect: str | None = None,
                 lease_ms: int = 1000, timeout_s: float = 5.0):
    """A Zenoh session in ``mode`` ("router", "peer" or "client") listening on and/or connecting
    to one endpoint, with multicast scouting off; :class:`ZenohError` when it cannot."""
    import zenoh

    conf = zenoh.Config()
    conf.insert_json5("mode", json.dumps(mode))
    conf.insert_json5("scouting/multicast/enabled", "false")
    conf.insert_json5("transport/link/tx/lease", str(int(lease_ms)))
    conf.insert_json5("transport/link/tx/keep_alive", "4")
    if listen:
        conf.insert_json5("listen/endpoints", json.dumps([listen]))
    if connect:
        conf.insert_json5("connect/endpoints", json.dumps([connect]))
        conf.insert_json5("connect/timeout_ms", str(int(timeout_s * 1000)))
        conf.insert_json5("connect/exit_on_failure", "true")
    if mode == "peer":
        conf.insert_json5("scouting/gossip/enabled", "true")
    try:
        return zenoh.open(conf)
    except Exception as exc:  # zenoh.ZError and friends
        where = listen or connect
        raise ZenohError(f"zenoh {mode} session on {where}: {str(exc).splitlines()[0] if str(exc) else exc!r}") \
            from None


def close_session(session, entities=(), timeout_s: float = 3.0) -> bool:
    """Undeclare ``entities`` then close ``session`` in a thread, waiting at most ``timeout_s``
    (Zenoh's close can block); True when it closed in time."""
    def work():
        for e in entities:
            try:
                e.undeclare()
            except Exception:
                pass
        try:
            session.close()
        except Exception:
            pass

    th = threading.Thread(target=work, daemon=True)
    th.start()
    th.join(timeout_s)
    return not th.is_alive()
