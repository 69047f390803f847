"""The daemon's wiring: one aiohttp application, the components, and their endpoint registry.

Each component registers its own routes with ``register_endpoint`` (Moonraker-style); the same
registry feeds ``/openapi.json``. Components are started in order and stopped in reverse.
"""
from __future__ import annotations

import asyncio
import gc
import logging
import time
from typing import TYPE_CHECKING, Callable, TypeVar

from aiohttp import web

from c5xd import __version__
from c5xd.http import openapi
from c5xd.http.auth import Authorizer
from c5xd.http.endpoints import Endpoint, Handler
from c5xd.http.bodies import BODY_TIMEOUT_KEY, JSON_LIMIT_KEY
from c5xd.http.disk import DISK_KEY, describe as describe_disk
from c5xd.http.connections import ConnectionGuard, descriptor_limit as guard_limit
from c5xd.config import Config
from c5xd.http.errors import ERROR_STYLE, error_middleware
from c5xd.bus import Bus
from c5xd.http.events import EventBus
from c5xd.http.origin import OriginGuard
from c5xd.storage import Storage

log = logging.getLogger("c5xd")

if TYPE_CHECKING:
    from c5xd.jobs.store import JobManager
    from c5xd.machine.model import Machine
    from c5xd.probing.offsets import Calibration
    from c5xd.probing.registrations import PartRegistration
    from c5xd.printer.printer import Printer
    from c5xd.printer.progress import ProgressModel
    from c5xd.jobs.queue import JobQueue
    from c5xd.jobs.slicer import Slicer

T = TypeVar("T")
SERVER_KEY: web.AppKey["Server"] = web.AppKey("server")


class Server:
    def __init__(self, config: Config):
        self.config = config
        self.started = time.time()
        self.endpoints: list[Endpoint] = []
        self.storage = Storage(config.state_path())
        self.events = EventBus()     # to clients (SSE)
        self.bus = Bus()              # between parts
        self.authorizer = Authorizer(config.auth)
        self.origin_guard = OriginGuard(config.server.host, config.server.allowed_hosts,
                                        config.server.allowed_origins)
        max_body = int(config.limits.max_upload_mb * 1024 * 1024)
        # "//api/printer/bed" (pyoctoprintapi's bed URL) is redirected (308) to the merged path,
        # as OctoPrint's Flask routing does
        merge = web.normalize_path_middleware(append_slash=False, merge_slashes=True)
        self.connections = ConnectionGuard(
            total=config.server.max_connections,
            per_client=config.server.max_connections_per_client,
            header_timeout=config.server.header_timeout)
        self.app = web.Application(
            middlewares=[self.connections.middleware, merge, error_middleware, self.origin_guard.middleware,
                         self.authorizer.middleware],
            client_max_size=max_body)
        self.app[SERVER_KEY] = self
        self.app.on_response_prepare.append(self.origin_guard.add_cors)
        self.app[JSON_LIMIT_KEY] = int(config.limits.max_json_kb * 1024)
        self.app[BODY_TIMEOUT_KEY] = float(config.server.body_timeout)
        self.app[DISK_KEY] = (self.storage.root, int(config.limits.disk_reserve_mb * 1e6))
        # routes answering errors in another API's shapes: resource -> "octoprint" / "moonraker"
        self._styled_resources: dict = {}
        self.app[ERROR_STYLE] = self._error_style
        self.components: dict[str, object] = {}
        self.loop_lag = (0.0, 0.0)  # (last, max) seconds
        self._lag_task: asyncio.Task | None = None
        self._checkpoint_task: asyncio.Task | None = None
        self.register_endpoint("GET", "/healthz", self._healthz, summary="Liveness probe")
        self.register_endpoint("GET", "/openapi.json", self._openapi,
                               summary="This API's OpenAPI document")
        self.register_endpoint("GET", "/api/c5xd/server", self._info, summary="Daemon information")
        self.events.register(self)
        self._load_components()

    def _load_components(self) -> None:
        # Imported here so each module stays importable on its own (tests, tools).
        from c5xd.jobs.store import JobManager
        from c5xd.machine.model import Machine
        from c5xd.octoprint import OctoPrintCompat
        from c5xd.probing.offsets import Calibration
        from c5xd.printer.printer import Printer
        from c5xd.jobs.queue import JobQueue
        from c5xd.jobs.slicer import Slicer
        self.components["machine"] = Machine(self)
        self.components["printer"] = Printer(self)
        from c5xd.printer.progress import ProgressModel
        self.components["progress"] = ProgressModel(self)
        from c5xd.printer.heaters import Heaters
        self.components["heaters"] = Heaters(self)
        self.components["calibration"] = Calibration(self)
        from c5xd.probing.registrations import PartRegistration
        self.components["registration"] = PartRegistration(self)
        self.components["slicer"] = Slicer(self)
        self.components["jobs"] = JobManager(self)
        self.components["queue"] = JobQueue(self)
        self.components["octoprint"] = OctoPrintCompat(self)
        from c5xd.moonraker import MoonrakerApi
        self.components["moonraker"] = MoonrakerApi(self)
        from c5xd.dashboard.routes import Dashboard
        self.components["dashboard"] = Dashboard(self)

    # -- typed lookup: parts get each other by type, created in one place, in dependency order
    def lookup(self, kind: type[T]) -> T:
        for comp in self.components.values():
            if isinstance(comp, kind):
                return comp
        raise LookupError(f"no {kind.__name__} component in this daemon")

    @property
    def machine(self) -> "Machine":
        return self.components["machine"]

    @property
    def printer(self) -> "Printer":
        return self.components["printer"]

    @property
    def progress(self) -> "ProgressModel":
        return self.components["progress"]

    @property
    def calibration(self) -> "Calibration":
        return self.components["calibration"]

    @property
    def registration(self) -> "PartRegistration":
        return self.components["registration"]

    @property
    def slicer(self) -> "Slicer":
        return self.components["slicer"]

    @property
    def jobs(self) -> "JobManager":
        return self.components["jobs"]

    @property
    def queue(self) -> "JobQueue":
        return self.components["queue"]

    def register_endpoint(self, method: str, path: str, handler: Handler, **doc) -> None:
        ep = Endpoint(method, path, handler, **doc)
        self.endpoints.append(ep)
        route = self.app.router.add_route(method, path, handler)
        if ep.tag in ("octoprint", "moonraker"):
            self._styled_resources[route.resource] = ep.tag
        if method == "GET":  # HEAD wherever GET is: the same headers, no body (aiohttp drops it)
            streams = ep.response_type in ("text/event-stream", "websocket")
            self.app.router.add_route("HEAD", path, _head_of_stream(ep) if streams else handler)

    def _error_style(self, request: web.Request) -> str:
        resource = getattr(request.match_info.route, "resource", None)
        return self._styled_resources.get(resource, "c5xd")

    async def start(self) -> None:
        for name, comp in self.components.items():
            if hasattr(comp, "start"):
                await comp.start()
        self._lag_task = asyncio.get_running_loop().create_task(self._watch_loop_lag())
        self._checkpoint_task = asyncio.get_running_loop().create_task(self._checkpoints())
        # The geometry stack leaves ~100k long-lived objects; a full garbage collection walks
        # them all (90 ms here, several times that on a busy machine), stalling the loop and
        # the print stream. Frozen, later collections skip them.
        gc.collect()
        gc.freeze()
        log.info("c5xd %s started, state in %s", __version__, self.storage.root)

    async def _watch_loop_lag(self, period: float = 0.1) -> None:
        """How late the event loop wakes a sleeper: a blocked loop shows here (and in /healthz)."""
        loop = asyncio.get_running_loop()
        while True:
            t0 = loop.time()
            await asyncio.sleep(period)
            lag = loop.time() - t0 - period
            self.loop_lag = (lag, max(self.loop_lag[1], lag))
            if lag > 0.25:
                log.warning("the event loop was blocked for %.0f ms", lag * 1000)

    async def _checkpoints(self, period: float = 10.0) -> None:
        while True:
            await asyncio.sleep(period)
            try:
                await asyncio.to_thread(self.storage.checkpoint)
            except Exception as exc:  # a busy database: the next round catches up
                log.warning("database checkpoint: %s", exc)

    async def stop(self) -> None:
        for task in (self._lag_task, self._checkpoint_task):
            if task is not None:
                task.cancel()
        for comp in reversed(list(self.components.values())):
            if hasattr(comp, "stop"):
                try:
                    await comp.stop()
                except Exception:
                    log.exception("stopping %s", type(comp).__name__)
        self.storage.close()

    async def _healthz(self, request: web.Request) -> web.Response:
        return web.json_response({"ok": True, "uptime": round(time.time() - self.started, 3),
                                  "loop_lag_ms": {"last": round(self.loop_lag[0] * 1000, 2),
                                                  "max": round(self.loop_lag[1] * 1000, 2)}})

    async def _openapi(self, request: web.Request) -> web.Response:
        return web.json_response(openapi.build(self.endpoints))

    async def _info(self, request: web.Request) -> web.Response:
        return web.json_response({
            "version": __version__, "state_dir": str(self.storage.root),
            "machine": str(self.config.machine), "simulate": self.config.simulate,
            "disk": describe_disk(*self.app[DISK_KEY]),
            "components": list(self.components)})


def _head_of_stream(ep: Endpoint) -> Handler:
    """HEAD of an endless stream: its headers, without subscribing to anything."""
    async def head(request: web.Request) -> web.Response:
        return web.Response(content_type=ep.response_type if "/" in ep.response_type
                            else "application/octet-stream")
    return head


async def run_server(server: Server, stop: asyncio.Event, ready: Callable[[str], None] | None = None):
    """Serve until ``stop`` is set; ``ready`` receives the URL once listening."""
    guard = server.connections
    runner = web.AppRunner(server.app, access_log=None, handle_signals=False,
                           keepalive_timeout=guard.header_timeout)
    await runner.setup()
    guard.attach(runner.server)
    log.info("HTTP: at most %d connections from one client, %d in all (descriptor limit %d); "
             "a request head within %g s", guard.per_client, guard.total,
             guard_limit(), guard.header_timeout)
    await server.start()
    site = web.TCPSite(runner, server.config.server.host, server.config.server.port)
    try:
        await site.start()
        sock = site._server.sockets[0]  # the real port when 0 was asked for
        host, port = sock.getsockname()[:2]
        url = f"http://{host}:{port}"
        server.url = url
        if ready:
            ready(url)
        await stop.wait()
    finally:
        server.events.close()
        await runner.cleanup()
        await server.stop()
