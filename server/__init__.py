"""The WebSocket bridge: ``fabflow serve`` / ``fabflow send`` and protocol v1 (docs/protocol.md).

A thin adapter from messages to engine runs; it knows nothing about geometry beyond the port
types' wire codecs.
"""

from .protocol import PROTOCOL_VERSION, ProtocolError

__all__ = ["PROTOCOL_VERSION", "ProtocolError", "BridgeServer", "ServerConfig", "AsyncClient",
           "Client", "BridgeError"]


def __getattr__(name: str):
    if name in ("BridgeServer", "ServerConfig"):
        from . import app

        return getattr(app, name)
    if name in ("AsyncClient", "Client", "BridgeError"):
        from . import client

        return getattr(client, name)
    raise AttributeError(name)
