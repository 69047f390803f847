"""OctoPrint's VirtualPrinter (a Marlin-like firmware simulator written by others) on a real pty.

The VirtualPrinter is a file-like object OctoPrint drives in-process; two threads bridge it to a
pseudo-terminal, so the link opens it as it would any serial port. The bridge can also spoil the
wire, as a bad cable does: lose a line on its way in (the firmware's line-number check catches
it), drop an ``ok`` or add a line of noise on the way out, say ``busy: processing``.

Not a corrupted byte on the way in: the VirtualPrinter answers a checksum mismatch with
``Resend: <current_line + 1>``, a count of every well-formed line it received, rejected ones
included, so with more than one line in flight it asks for a line never sent and skips the ones
between (OctoPrint, one line in flight, never sees it). The link fails such a job, saying so.

Only the settings object is ours: the plugin reads its options through OctoPrint's settings API
(``get``, ``get_int``, ...), here over the plugin's own defaults with the test's overrides.
Every command the firmware accepts is recorded (``executed``), in order, with its line number.
"""
from __future__ import annotations

import os
import random
import tempfile
import threading
import time
import tty

from octoprint.plugins.virtual_printer import VirtualPrinterPlugin
from octoprint.plugins.virtual_printer.virtual import VirtualPrinter
from serial import SerialTimeoutException


class PluginSettings:
    """OctoPrint's plugin settings interface over a dict: the plugin's defaults, then ours."""

    def __init__(self, overrides: dict | None = None, folder: str = "."):
        self.data = _merge(VirtualPrinterPlugin().get_settings_defaults(), overrides or {})
        self.folder = folder

    def global_get_basefolder(self, name: str) -> str:      # the virtual SD card's folder
        path = os.path.join(self.folder, name)
        os.makedirs(path, exist_ok=True)
        return path

    def get(self, path, merged=False, **kwargs):
        node = self.data
        for key in path:
            node = node[key]
        return node

    def get_int(self, path, **kwargs):
        value = self.get(path)
        return None if value is None else int(value)

    def get_float(self, path, **kwargs):
        value = self.get(path)
        return None if value is None else float(value)

    def get_boolean(self, path, **kwargs):
        return bool(self.get(path))


def _merge(base: dict, over: dict) -> dict:
    out = dict(base)
    for k, v in over.items():
        out[k] = _merge(out[k], v) if isinstance(v, dict) and isinstance(out.get(k), dict) else v
    return out


def _plugin_manager():
    """OctoPrint's plugin manager, which the VirtualPrinter asks for its action hooks: an empty
    one (no plugins loaded) unless this process already made one."""
    from octoprint.plugin import plugin_manager
    try:
        return plugin_manager()
    except ValueError:
        return plugin_manager(init=True, plugin_folders=[], plugin_entry_points=None)


class RecordingPrinter(VirtualPrinter):
    """The VirtualPrinter, noting each command it goes on to execute (after its line checks)."""

    def __init__(self, *args, **kwargs):
        self.executed: list[tuple[int, str]] = []
        _plugin_manager()
        super().__init__(*args, **kwargs)

    def _note(self, data: str) -> None:
        self.executed.append((self.lastN, data.strip()))

    def _gcode_G(self, code, data):
        self._note(data)
        return False            # not handled here: the printer's own handler runs next

    def _gcode_M(self, code, data):
        self._note(data)
        return False

    def _gcode_T(self, code, data):
        self._note(data)
        return super()._gcode_T(code, data)


# The VirtualPrinter's default scripted errors (lines 100, 105, 110, 115) are kept where a test
# wants them; "clean" means none.
CLEAN = {"simulated_errors": [], "throttle": 0.0, "enable_eeprom": False}


class VirtualPrinterPort:
    """A VirtualPrinter behind a pty; ``port`` is the path a host opens."""

    def __init__(self, settings: dict | None = None, *, lose: float = 0.0, drop_oks: float = 0.0,
                 noise: float = 0.0, busy: float = 0.0, seed: int = 0):
        self._folder = tempfile.mkdtemp(prefix="c5xd-vp-")
        self.printer = RecordingPrinter(PluginSettings({**CLEAN, **(settings or {})}, self._folder), None,
                                        data_folder=self._folder, read_timeout=0.05)
        # Its write() holds the lock its resend answer needs while it waits for room in its
        # 64-byte receive buffer: with more than one line in flight (OctoPrint sends one) a full
        # buffer and a resend deadlock it for the write timeout (10 s). A short one, retried
        # outside the lock, is a UART with flow control.
        self.printer.write_timeout = 0.005
        self.lose, self.drop_oks, self.noise, self.busy = lose, drop_oks, noise, busy
        self.rng = random.Random(seed)
        self.lost = self.dropped = 0
        self.numbered = 0   # numbered lines the host sent, lost ones included
        self._master, self._slave = os.openpty()
        tty.setraw(self._slave)
        self.port = os.ttyname(self._slave)
        self._stop = threading.Event()
        self._threads = [threading.Thread(target=self._host_to_printer, daemon=True),
                         threading.Thread(target=self._printer_to_host, daemon=True)]
        for t in self._threads:
            t.start()

    @property
    def executed(self) -> list[str]:
        """Commands run, in order, without the ones a host sends on its own (polls, M110)."""
        return [c for _, c in self.printer.executed
                if c.split()[0].upper() not in ("M105", "M110", "M114")]

    def _host_to_printer(self) -> None:
        pending = b""
        while not self._stop.is_set():
            try:
                data = os.read(self._master, 4096)
            except OSError:
                return
            pending += data
            *lines, pending = pending.split(b"\n")
            for line in lines:
                self.numbered += line.startswith(b"N")
                if self.lose and line.startswith(b"N") and self.rng.random() < self.lose:
                    self.lost += 1
                    continue
                data = line + b"\n"
                while data and not self._stop.is_set():     # its receive buffer takes a part
                    try:
                        written = self.printer.write(data)
                    except SerialTimeoutException:      # no room yet: wait, as RTS would
                        time.sleep(0.001)
                        continue
                    except Exception:       # closed under us
                        return
                    if not written and self.printer.incoming is None:
                        return
                    data = data[written:]

    def _printer_to_host(self) -> None:
        while not self._stop.is_set():
            line = self.printer.readline()
            if not line:
                continue
            if self.drop_oks and line.strip() == b"ok" and self.rng.random() < self.drop_oks:
                self.dropped += 1
                continue
            out = line if line.endswith(b"\n") else line + b"\n"
            if self.noise and self.rng.random() < self.noise:
                out = bytes(self.rng.choice(b"#$%&<>?@[]^_{|}~") for _ in range(8)) + b"\n" + out
            if self.busy and self.rng.random() < self.busy:
                out = b"echo:busy: processing\n" + out
            try:
                os.write(self._master, out)
            except OSError:
                return

    def close(self) -> None:
        self._stop.set()
        # its planner thread must be idle when it closes, or it trips over its own teardown
        deadline = time.monotonic() + 2
        while self.printer.buffered is not None and self.printer.buffered.unfinished_tasks \
                and time.monotonic() < deadline:
            time.sleep(0.01)
        self.printer.close()
        for fd in (self._master, self._slave):
            try:
                os.close(fd)
            except OSError:
                pass
        for t in self._threads:
            t.join(2)
