"""Serving the explorer: a Panel (Bokeh) server on a local address, one page per browser session."""

from __future__ import annotations

import errno
import json
import socket
import sys
import webbrowser
from typing import Callable
from urllib.parse import urlsplit

from pamarm.io.config import load_rig
from pamarm.params import PamarmError

#: What to install when Panel is missing.
INSTALL_HINT = "pip install 'pamarm[explore]'"


class ExploreError(PamarmError, RuntimeError):
    """The explorer cannot start: Panel is missing, or the address cannot be served."""


def _import_panel():
    try:
        import panel  # noqa: F401
    except ImportError:
        raise ExploreError(f"pamarm explore needs Panel, which is not installed: {INSTALL_HINT}") from None


def _port_error(address: str, port: int, exc: OSError) -> ExploreError:
    why = "address already in use" if exc.errno == errno.EADDRINUSE else (exc.strerror or str(exc))
    return ExploreError(f"--port {port}: cannot serve on {address}:{port} ({why}); choose another --port, "
                        f"or --port 0 for any free port")


def _usable_port(address: str, port: int) -> int:
    """``port`` if ``address:port`` can be bound now (a free one for 0); a one-line error if not."""
    family = socket.AF_INET6 if ":" in address else socket.AF_INET
    try:
        with socket.socket(family, socket.SOCK_STREAM) as s:
            s.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)  # as the server will
            s.bind((address, port))
            return s.getsockname()[1]
    except socket.gaierror as exc:
        raise ExploreError(f"--address {address}: not an address of this computer ({exc.strerror})") from None
    except OSError as exc:
        if exc.errno == errno.EADDRNOTAVAIL:
            raise ExploreError(f"--address {address}: not an address of this computer") from None
        raise _port_error(address, port, exc) from None


def _origins(address: str, port: int) -> list[str]:
    """The hosts whose pages may open the session's websocket: the served address, and localhost."""
    hosts = {address, "localhost", "127.0.0.1"}
    if address in ("0.0.0.0", "::"):
        hosts.add("*")  # served on every interface: pages from any of the machine's names
    return sorted(f"{h}:{port}" for h in hosts)


def url_for(address: str, port: int) -> str:
    host = f"[{address}]" if ":" in address else address
    return f"http://{host}:{port}/"


def build_server(rig_path: str | None, *, port: int = 5006, address: str = "127.0.0.1",
                 say: Callable[[str], None] = lambda line: None):
    """A Panel server (not yet started) for the explorer of ``rig_path``, and its URL.

    The rig is loaded (and its own case simulated once, which compiles or loads the kernel) before
    anything is served, so that a bad rig file fails at once and the first page is quick.
    """
    _import_panel()
    import panel as pn

    from pamarm.explore.app import DISCONNECTED, Explorer
    from pamarm.explore.settings import ExplorerModel
    from pamarm.sim.engine import simulate

    rig = load_rig(rig_path)
    model = ExplorerModel(rig, rig_path)
    port = _usable_port(address, port)  # before the warm-up: a port in use fails at once
    say("pamarm explore: preparing the simulation (the first run after an install compiles the kernel)")
    try:
        simulate(rig, throw=False)
    except PamarmError:
        pass  # an infeasible rig file still opens: the page says why it cannot run

    pn.config.notifications = True
    pn.config.disconnect_notification = DISCONNECTED

    def page():
        return Explorer(model).view()

    try:
        server = pn.serve({"/": page}, port=port, address=address, websocket_origin=_origins(address, port),
                          show=False, start=False, title="pamarm explore", verbose=False)
    except OSError as exc:
        raise _port_error(address, port, exc) from None
    return server, url_for(address, port)


def serve(rig_path: str | None, *, port: int = 5006, address: str = "127.0.0.1", open_browser: bool = True,
          say: Callable[[str], None] = lambda line: None, as_json: bool = False) -> int:
    """Serve the explorer until interrupted; print its address on stdout (as one JSON object
    ``{"url", "address", "port"}`` with ``as_json``)."""
    server, url = build_server(rig_path, port=port, address=address, say=say)
    server.start()
    if as_json:
        sys.stdout.write(json.dumps({"url": url, "address": address, "port": urlsplit(url).port}) + "\n")
    else:
        sys.stdout.write(f"pamarm explore: serving {url} (Ctrl-C stops)\n")
    sys.stdout.flush()
    if open_browser:
        try:
            webbrowser.open(url)
        except webbrowser.Error:
            say(f"pamarm explore: no browser could be opened; open {url} yourself")
    try:
        server.io_loop.start()
    except KeyboardInterrupt:
        pass
    finally:
        server.stop()
    say("pamarm explore: stopped")
    return 0
