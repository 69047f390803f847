"""The daemon's configuration: one YAML file, validated once at load.

Every option has a default, so an empty file (or none) is a working config that drives the
built-in simulator on loopback. Errors name the option as it is spelt in the file.
"""
from __future__ import annotations

import ipaddress
from pathlib import Path
from typing import Literal

import yaml
from pydantic import BaseModel, ConfigDict, Field, ValidationError, field_validator, model_validator

from c5xd import DEFAULT_PORT
from c5xd.machine import bundled as machines


class ConfigError(ValueError):
    """A config problem, as one line naming the file and the option."""


class _Section(BaseModel):
    model_config = ConfigDict(extra="forbid", validate_assignment=True)


class ServerConfig(_Section):
    host: str = "127.0.0.1"
    port: int = Field(DEFAULT_PORT, ge=0, le=65535)
    # Host names (besides IP literals, localhost, this machine's name and `host`) that requests
    # may be addressed to; "*" for any (behind a reverse proxy that checks it). c5xd/http/origin.py.
    allowed_hosts: list[str] = []
    # Web origins other than the daemon's own whose pages may call the API ("*": any).
    allowed_origins: list[str] = []
    # A connection that has not sent a whole request head this many seconds after it opened,
    # or after its last answer (idle keep-alive), is closed (c5xd/http/connections.py).
    header_timeout: float = Field(10.0, gt=0, le=3600)
    # A request body that sends nothing for this many seconds (between two reads, as nginx's
    # client_body_timeout) is answered 408 and its connection closed (c5xd/http/bodies.py).
    body_timeout: float = Field(60.0, gt=0, le=3600)
    # HTTP connections held at once, from one client address and in all (never more than the
    # process's descriptor limit less those kept for the printer, the database and the jobs).
    max_connections: int = Field(512, ge=8, le=100000)
    max_connections_per_client: int = Field(64, ge=1, le=100000)

    @field_validator("allowed_hosts", "allowed_origins")
    @classmethod
    def _patterns(cls, values: list[str], info) -> list[str]:
        from c5xd.http.origin import check_pattern
        what = "origin" if info.field_name == "allowed_origins" else "host"
        return [check_pattern(v, what) for v in values]


class MoonrakerConfig(_Section):
    # Moonraker's address as Mainsail reaches it: http(s)://host[:port] (7125 by default)
    url: str
    # Moonraker's API key (its [authorization] section), sent as X-Api-Key; none on a trusted
    # network (trusted_clients)
    api_key: str | None = None

    @field_validator("url")
    @classmethod
    def _http_url(cls, url: str) -> str:
        from urllib.parse import urlsplit
        parts = urlsplit(url.strip())
        try:
            port = parts.port
        except ValueError:
            port = -1
        if parts.scheme not in ("http", "https") or not parts.hostname or port == -1 \
                or parts.path not in ("", "/") or parts.query or parts.fragment:
            raise ValueError(f"{url!r} is not Moonraker's address: give http://host[:port] "
                             "(as Mainsail reaches it, e.g. http://printer.local:7125)")
        return f"{parts.scheme}://{parts.netloc}"

    @field_validator("api_key")
    @classmethod
    def _key(cls, key: str | None) -> str | None:
        if key is not None and (not key.strip() or any(c.isspace() for c in key)):
            raise ValueError("the API key is one word, as Moonraker's "
                             "/access/api_key gives it")
        return key


class PrinterConfig(_Section):
    # A serial device (/dev/ttyACM0) or a pyserial URL (socket://host:port); None = simulator.
    port: str | None = None
    # A Klipper printer behind Moonraker instead of a serial port (c5xd/printer/moonraker/)
    moonraker: MoonrakerConfig | None = None
    baud: int = Field(115200, gt=0)
    in_flight: int = Field(4, ge=1, le=64)
    # seconds of silence (no answer at all) before a line counts as lost and the firmware as hung
    timeout: float = Field(10.0, gt=0, le=3600)
    # seconds without a job line accepted (busy:, wait and answered polls are not progress)
    stall_timeout: float = Field(120.0, gt=0, le=86400)
    # planned seconds of motion a print may have sent ahead of the machine (as Klipper's
    # buffer_time_high): what a pause or a cancel waits for, besides the move under way
    motion_ahead: float = Field(2.0, gt=0, le=600)


class SimulatorConfig(_Section):
    enabled: bool = False
    # How many times faster than real time moves, dwells and heating run (inf: instantly).
    speed: float = Field(1.0, gt=0)
    dialect: Literal["rrf", "marlin"] = "rrf"
    # The part really on the platter (a mesh in the job's mesh frame, placed as the job's
    # placement says), which the simulated probe touches: a registration finds how it differs
    # from the job's mesh. None: the part is the job's mesh itself.
    part: str | None = None

    @field_validator("part")
    @classmethod
    def _mesh_file(cls, v: str | None) -> str | None:
        if v is None:
            return v
        from c5xd.jobs.files import MESH_TYPES
        if Path(v).suffix.lower().lstrip(".") not in MESH_TYPES:
            raise ValueError(f"{v!r} is not a mesh file ({', '.join(MESH_TYPES)})")
        return v


class AuthConfig(_Section):
    api_keys: list[str] = []
    trusted_networks: list[str] = []

    @field_validator("api_keys")
    @classmethod
    def _keys_long_enough(cls, keys: list[str]) -> list[str]:
        for key in keys:
            if len(key) < 8:
                raise ValueError("each API key must be at least 8 characters long")
        return keys

    @field_validator("trusted_networks")
    @classmethod
    def _cidrs(cls, nets: list[str]) -> list[str]:
        for net in nets:
            try:
                ipaddress.ip_network(net, strict=False)
            except ValueError:
                raise ValueError(f"{net!r} is not a network in CIDR notation (e.g. 192.168.1.0/24)")
        return nets

    @property
    def configured(self) -> bool:
        return bool(self.api_keys or self.trusted_networks)


class LimitsConfig(_Section):
    max_upload_mb: float = Field(200.0, gt=0)
    max_settings_kb: float = Field(64.0, gt=0)
    max_json_kb: float = Field(1024.0, gt=0)       # a JSON request body, counted as it arrives
    max_gcode_line_kb: float = Field(64.0, gt=0)   # one line of an uploaded G-code file
    # free space an upload must leave on the state folder's disk: for the database and the
    # print's records (c5xd/http/disk.py); an upload that would not is a 507
    disk_reserve_mb: float = Field(32.0, ge=0)


class QueueConfig(_Section):
    # False: review, then print: a job prints only when someone starts it (c5xd/jobs/queue.py).
    # Strict: "yes" or "1" in the file is an error naming queue.autostart, never a guess.
    autostart: bool = Field(False, strict=True)


class SlicingConfig(_Section):
    workers: int = Field(1, ge=1, le=16)
    start_method: Literal["spawn", "forkserver"] = "forkserver"
    # CPU priority of slicing workers (os.nice increment): below the daemon's own.
    nice: int = Field(10, ge=0, le=19)
    # A slicing that runs longer than this fails (its worker is killed); seconds.
    time_limit_s: float = Field(1800.0, gt=0)
    # Submission checks (mesh and boundary, G-code) run at once, each in its own process; more
    # wait their turn, and past max_waiting_checks a submission is told to come back (429).
    max_checks: int = Field(2, ge=1, le=16)
    max_waiting_checks: int = Field(16, ge=0, le=1000)


class Config(_Section):
    server: ServerConfig = ServerConfig()
    printer: PrinterConfig = PrinterConfig()
    simulator: SimulatorConfig = SimulatorConfig()
    machine: str = machines.DEFAULT  # a bundled machine's name or a path (c5xd/machine/bundled.py)
    state_dir: str = "~/.local/state/c5xd"
    auth: AuthConfig = AuthConfig()
    limits: LimitsConfig = LimitsConfig()
    queue: QueueConfig = QueueConfig()
    slicing: SlicingConfig = SlicingConfig()

    @model_validator(mode="after")
    def _loopback_without_auth(self) -> "Config":
        if not self.auth.configured and not _is_loopback(self.server.host):
            raise ValueError(
                f"server.host {self.server.host!r} is not a loopback address, but no auth is "
                "configured: set auth.api_keys or auth.trusted_networks, or listen on 127.0.0.1")
        return self

    @model_validator(mode="after")
    def _one_printer(self) -> "Config":
        if self.printer.moonraker is not None:
            if self.printer.port:
                raise ValueError("printer.port and printer.moonraker both set: a printer is "
                                 "a serial port or a Klipper behind Moonraker, not both")
            if self.simulator.enabled:
                raise ValueError("simulator.enabled and printer.moonraker both set: the "
                                 "simulator is a serial printer; drop one")
        return self

    @property
    def simulate(self) -> bool:
        return self.simulator.enabled or (not self.printer.port and self.printer.moonraker is None)

    @property
    def moonraker(self) -> "MoonrakerConfig | None":
        return self.printer.moonraker

    def machine_path(self, base: Path | None = None) -> Path:
        """The machine config file: ``machine`` as a path (next to the config file, then in the
        current folder) or a bundled machine's name. ConfigError naming the option if neither."""
        try:
            return machines.resolve(self.machine, tuple(b for b in (base, Path.cwd()) if b))
        except ValueError as exc:
            raise ConfigError(str(exc)) from None

    def state_path(self) -> Path:
        return Path(self.state_dir).expanduser()


def check_machine(config: Config) -> None:
    """Load the machine model once at start-up, so a wrong path or option is said now, naming
    the option, rather than when the first job is sliced."""
    from kinematics import load_machine
    path = config.machine_path()
    try:
        load_machine(str(path))
    except ValueError as exc:
        raise ConfigError(f"option 'machine' ({path}): {exc}") from None


def _is_loopback(host: str) -> bool:
    if host == "localhost":
        return True
    try:
        return ipaddress.ip_address(host).is_loopback
    except ValueError:
        return False


def _option_name(loc: tuple) -> str:
    return ".".join(str(p) for p in loc if not str(p).startswith("function-"))


def describe_validation_error(exc: ValidationError, where: str) -> str:
    """One line per problem, each naming the option as spelt in the YAML."""
    parts = []
    for err in exc.errors():
        name = _option_name(err["loc"])
        msg = err["msg"].removeprefix("Value error, ")
        if err["type"] == "extra_forbidden":
            msg = "unknown option"
        parts.append(f"option '{name}': {msg}" if name else msg)
    return f"{where}: " + "; ".join(parts)


def load_config(path: str | Path | None = None, overrides: dict | None = None) -> Config:
    """Read and validate the YAML file (or defaults), applying command-line overrides.

    ``overrides`` maps dotted option names ("server.port") to values; None values are skipped.
    """
    data: dict = {}
    where = "config"
    if path is not None:
        where = f"config {path}"
        try:
            text = Path(path).read_text()
        except OSError as exc:
            raise ConfigError(f"{where}: cannot read: {exc.strerror}") from None
        try:
            data = yaml.safe_load(text) or {}
        except yaml.YAMLError as exc:
            mark = getattr(exc, "problem_mark", None)
            at = f" at line {mark.line + 1}" if mark else ""
            raise ConfigError(f"{where}: not valid YAML{at}") from None
        if not isinstance(data, dict):
            raise ConfigError(f"{where}: the top level must be a mapping of options")
    for dotted, value in (overrides or {}).items():
        if value is None:
            continue
        node = data
        *parents, leaf = dotted.split(".")
        for key in parents:
            node = node.setdefault(key, {}) if isinstance(node.get(key, {}), dict) else {}
        node[leaf] = value
    try:
        config = Config.model_validate(data)
    except ValidationError as exc:
        raise ConfigError(describe_validation_error(exc, where)) from None
    if config.simulator.part is not None:
        part = Path(config.simulator.part).expanduser()
        if not part.is_absolute():
            part = (Path(path).resolve().parent if path is not None else Path.cwd()) / part
        if not part.is_file():
            raise ConfigError(f"{where}: option 'simulator.part': no mesh file {str(part)!r}")
        config.simulator.part = str(part)
    if path is not None and not Path(config.machine).is_absolute():
        # fixed now, relative to the file; left as it is when nothing matches, for
        # check_machine to say so
        try:
            config.machine = str(config.machine_path(Path(path).resolve().parent))
        except ConfigError:
            pass
    return config
