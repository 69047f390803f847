"""What a part sees of the daemon: its config, storage, buses, endpoint registry and the other parts.

Parts are created in one place (``c5xd.http.server.Server``) and typed against this protocol,
never against the server module, so imports run one way: the server imports the parts, the
parts import the libraries below them and each other downwards only. A part that needs a
part above it is told by a bus event instead (``c5xd.bus``).
"""
from __future__ import annotations

from typing import Any, Protocol, TypeVar

from c5xd.bus import Bus
from c5xd.config import Config
from c5xd.http.events import EventBus
from c5xd.storage import Storage

T = TypeVar("T")


class Daemon(Protocol):
    config: Config
    storage: Storage
    events: EventBus      # to clients (server-sent events, websockets)
    bus: Bus              # between parts
    url: str

    def register_endpoint(self, method: str, path: str, handler: Any, **doc) -> None: ...

    def lookup(self, kind: type[T]) -> T: ...

    # The parts, by name. Typed as Any here: naming their classes would import every part into
    # this module, which every part imports; ``lookup(Type)`` gives a typed one.
    @property
    def machine(self) -> Any: ...

    @property
    def printer(self) -> Any: ...

    @property
    def progress(self) -> Any: ...

    @property
    def calibration(self) -> Any: ...

    @property
    def slicer(self) -> Any: ...

    @property
    def jobs(self) -> Any: ...

    @property
    def queue(self) -> Any: ...

    @property
    def registration(self) -> Any: ...
