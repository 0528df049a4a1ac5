"""The one builder of a Zenoh session's configuration, for the service, the clients, the bridge and the tools.

Every session of ARTgrid is configured the same way: a mode (``client``, ``peer`` or ``router``), the locators
it connects to, the ones it listens on (a peer or router given none listens on nothing, never on Zenoh's default
of every interface) and multicast scouting off unless asked for, so nothing joins a network it was not pointed
at. Imports ``zenoh`` only when called.
"""

from __future__ import annotations

import json
from collections.abc import Iterable
from typing import TYPE_CHECKING

if TYPE_CHECKING:
    import zenoh

__all__ = ["zenoh_config"]


def zenoh_config(
    mode: str, connect: Iterable[str] = (), listen: Iterable[str] = (), *, scouting: bool = False
) -> zenoh.Config:
    """A ``zenoh.Config`` for ``mode`` connecting to ``connect`` and (unless a client) listening on ``listen``."""
    import zenoh

    config = zenoh.Config()
    config.insert_json5("mode", json.dumps(mode))
    if mode != "client":  # always set: Zenoh's default for a peer would listen on every interface
        config.insert_json5("listen/endpoints", json.dumps(list(listen)))
    config.insert_json5("connect/endpoints", json.dumps(list(connect)))
    config.insert_json5("scouting/multicast/enabled", json.dumps(scouting))
    return config
