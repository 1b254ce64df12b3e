"""What the viewer's command line checks before anything loads: the speeds, whether
a display exists, whether the web viewer's port is free (no simulation, JAX or Warp imported here)."""

from __future__ import annotations

import errno
import os
import socket
import sys

from qw_warp.errors import ConfigError

SPEEDS = (1.0, 0.5, 0.25, 0.1, 0.05)
"""Simulated seconds per wall-clock second the viewer can run at: real time or slower."""


def display_available() -> bool:
    """Whether a desktop window can open: always on macOS and Windows, elsewhere where an X or
    Wayland display is set."""
    if sys.platform in ("darwin", "win32"):
        return True
    return bool(os.environ.get("DISPLAY") or os.environ.get("WAYLAND_DISPLAY"))


def check_port_free(host: str, port: int) -> None:
    """Raise ``ConfigError`` unless ``host:port`` can be listened on (Viser would quietly take the
    next free port instead)."""
    try:
        infos = socket.getaddrinfo(host, port, type=socket.SOCK_STREAM)
    except socket.gaierror as err:
        raise ConfigError(f"--host {host}: {err.strerror}") from None
    family, kind, proto, _, address = infos[0]
    with socket.socket(family, kind, proto) as probe:
        probe.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)
        try:
            probe.bind(address)
        except OSError as err:
            if err.errno == errno.EADDRINUSE:
                raise ConfigError(f"--port {port} is in use on {host}; pick another with --port") from None
            raise ConfigError(f"--host {host} --port {port}: {err.strerror or err}") from None
