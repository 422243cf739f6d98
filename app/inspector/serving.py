"""Serving the inspector: the bind checks (viser silently moves to the next free port and
hangs on a bad host), the server start, the `Inspector` that ties the catalog, the run
cache and the pages together, and `occluscope serve`."""

from __future__ import annotations

import contextlib
import io
import socket
import threading
import time
import warnings
from pathlib import Path
from typing import Any

from occluscope import scenarios as bundled

from ..common import UserError
from .catalog import Catalog
from .page import Page
from .runs import Runs

INITIAL_LIMITS = {"risk": 0.01}  # the paper's R_max for scenario 1


def check_bind(host: str, port: int) -> None:
    """Raise a one-line UserError if (host, port) cannot be bound."""
    try:
        infos = socket.getaddrinfo(host, port, type=socket.SOCK_STREAM)
    except (socket.gaierror, UnicodeError) as e:
        raise UserError(f"host {host!r}: cannot resolve ({e})") from None
    fam, _, _, _, addr = infos[0]
    s = socket.socket(fam, socket.SOCK_STREAM)
    try:
        s.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)
        s.bind(addr)
    except OSError as e:
        if port and e.errno in (98, 48, 10048):  # EADDRINUSE on Linux, macOS, Windows
            raise UserError(
                f"port {port} on {host} is already in use "
                "(another server?); choose another with --port"
            ) from None
        raise UserError(f"cannot listen on {host}:{port}: {e.strerror or e}") from None
    finally:
        s.close()


def quiet_console() -> None:
    """What the server's console should not show: a camera hint for a page that closed a
    moment ago is simply dropped (viser warns about it, which tells the user nothing)."""
    warnings.filterwarnings(
        "ignore", message=r"Queued a \w+ on a closed connection", category=UserWarning
    )


def open_server(host: str, port: int) -> Any:
    """A ViserServer on exactly (host, port), or a one-line UserError."""
    import viser

    check_bind(host, port)
    quiet_console()
    quiet = io.StringIO()
    with contextlib.redirect_stdout(quiet):
        server = viser.ViserServer(host=host, port=port, label="occluscope", verbose=False)
    got = server.get_port()
    if port and got != port:
        server.stop()
        raise UserError(
            f"port {port} on {host} is already in use (viser would have moved "
            f"to {got}); choose another with --port"
        )
    return server


class Inspector:
    """The viser app. `Inspector(...)` starts serving at once; `close()` stops it.

    scenario: a catalogued name or an XML path (added to the catalog); scenario_dir: its
    XML files are offered too; out_dir: where "save recording" writes; max_runs: runs kept.
    """

    def __init__(
        self,
        scenario: str = "left-turn-cyclist",
        scenario_dir: Path | None = None,
        *,
        host: str = "127.0.0.1",
        port: int = 8080,
        out_dir: Path | None = None,
        max_runs: int = 6,
        max_time: float | None = None,
        limits: dict[str, float] | None = None,
    ) -> None:
        from ..common import scenario_folder, scenario_path

        sd = scenario_folder(scenario_dir)
        extra = None
        if scenario not in Catalog(sd):
            extra = scenario_path(scenario, sd)
        self.catalog = Catalog(sd, extra)
        self.first_scenario = self.catalog.extra_name if extra is not None else scenario
        self.out_dir = Path(out_dir) if out_dir else Path.cwd()
        self.initial_limits = dict(INITIAL_LIMITS if limits is None else limits)
        self.server = open_server(host, port)
        self.host = host
        self.port = self.server.get_port()
        from occluscope.layers import LAYERS

        self.layer_names = tuple(LAYERS)
        self.runs = Runs(self.catalog.load, max_runs=max_runs, max_time=max_time)
        self._lock = threading.Lock()
        self._closing = False
        self.pages: dict[int, Page] = {}  # client id -> its page
        self.server.on_client_connect(self._connect)
        self.server.on_client_disconnect(self._disconnect)

    def _connect(self, client: Any) -> None:
        """Every browser page gets its own panel, scene and setting; runs are shared."""
        with self._lock:
            if self._closing or client.client_id in self.pages:
                return
        page = Page(
            self.runs,
            self.catalog,
            gui=client.gui,
            scene=client.scene,
            layers=self.layer_names,
            cameras=lambda: [client],
            clients=lambda: [client],
            atomic=client.atomic,
            scenario=self.first_scenario,
            limits=self.initial_limits,
            out_dir=self.out_dir,
        )
        client.camera.on_update(page.on_camera)
        with self._lock:
            closing = self._closing
            if not closing:
                self.pages[client.client_id] = page
        if closing:
            page.close()
            return
        page.refresh()

    def _disconnect(self, client: Any) -> None:
        with self._lock:
            page = self.pages.pop(client.client_id, None)
        if page is not None:
            page.close()

    @property
    def url(self) -> str:
        host = "localhost" if self.host in ("0.0.0.0", "::") else self.host
        if ":" in host:
            host = f"[{host}]"
        return f"http://{host}:{self.port}"

    @property
    def max_runs(self) -> int:
        return self.runs.max_runs

    @property
    def stats(self) -> dict[str, int]:
        with self.runs.lock:
            return dict(self.runs.stats)

    @property
    def failed(self) -> dict:
        with self.runs.lock:
            return dict(self.runs.failed)

    @property
    def last_error(self) -> str | None:
        return self.runs.last_error

    def wait_idle(self, timeout: float = 60.0) -> bool:
        """Block until every wanted run and baseline is done (or failed), then redraw
        every page."""
        end = time.monotonic() + timeout
        while not self.runs.idle():
            if time.monotonic() > end:
                return False
            time.sleep(0.05)
        with self._lock:
            pages = list(self.pages.values())
        for p in pages:
            p.refresh(wait=True)
        return True

    def close(self) -> None:
        with self._lock:
            self._closing = True
            pages = list(self.pages.values())
            self.pages.clear()
        for p in pages:
            p.close()
        self.runs.close()
        self.catalog.close()
        with contextlib.redirect_stdout(io.StringIO()):
            self.server.stop()

    def __enter__(self) -> Inspector:
        return self

    def __exit__(self, *exc) -> None:
        self.close()


def cmd_serve(args) -> int:
    out = getattr(args, "out", None)
    if out is not None and not Path(out).is_dir():
        raise UserError(f"output folder {out}: no such folder")
    from ..common import scenario_folder

    sd = scenario_folder(args.scenario_dir)
    if args.scenario not in bundled.BUNDLED:
        # A broken file named on the command line is a one-line error, not a page that
        # shows nothing but the error.
        from ..common import load_scenario

        load_scenario(args.scenario, sd)
    import logging

    # A port scanner or a half-open connection is not an error of ours: websockets would
    # log each failed handshake with a traceback.
    logging.getLogger("websockets.server").setLevel(logging.CRITICAL)
    insp = Inspector(
        args.scenario,
        sd,
        host=args.host,
        port=args.port,
        out_dir=Path(out) if out else None,
    )
    print(f"occluscope inspector: {insp.url}  (Ctrl-C to stop)", flush=True)
    try:
        while True:
            time.sleep(0.5)
    except KeyboardInterrupt:
        from ..common import interrupt_heard

        interrupt_heard()  # closing the server takes its time
    finally:
        insp.close()
    print("occluscope inspector stopped", flush=True)
    return 0
