"""The Klipper stack a Klipper user runs, without hardware: klippy (linux-process MCU, its
commands to a file) and an unmodified Moonraker in front of it, each in its own virtualenv.

Both come from ``../shared/`` (``KLIPPER_DIR`` and ``MOONRAKER_DIR`` override) and are copied to
a temporary folder, ``../shared`` being read-only: Klipper once for the run, with its C helper
compiled there (klippy builds it next to itself; tests/klipper/klippy.py's ``build_once``).
The virtualenvs take minutes to build, so they are kept under the system's temporary folder,
keyed by the Python version and both requirement files: a later session with the same
requirements reuses them (``venvs``). How to run the stack by hand:
``../shared/moonraker/README.md``; what c5xd relies on from it is restated in
``docs/moonraker.md``.
"""
from __future__ import annotations

import hashlib
import json
import os
import shutil
import signal
import socket
import subprocess
import sys
import tempfile
import time
import urllib.request
from pathlib import Path

from tests.klipper.klippy import PRINTER_CFG, REPO, SOURCE as KLIPPER

MOONRAKER = Path(os.environ.get("MOONRAKER_DIR", REPO.parent / "shared" / "moonraker"))
KLIPPY_REQ = KLIPPER / "scripts" / "klippy-requirements.txt"
MOONRAKER_REQ = MOONRAKER / "scripts" / "moonraker-requirements.txt"


def missing() -> str | None:
    """Why the stack cannot run here (None: it can)."""
    for what, path in (("Klipper", KLIPPER / "klippy" / "klippy.py"),
                       ("Moonraker", MOONRAKER / "moonraker" / "moonraker.py")):
        if not path.is_file():
            return f"no {what} extract at {path.parents[1]}: the tests through Moonraker need it"
    return None


def _moonraker_requirements() -> str:
    # its wheel folder (--find-links=python_wheels) is not in the extract
    return "".join(line for line in MOONRAKER_REQ.read_text().splitlines(keepends=True)
                   if not line.startswith("--find-links"))


def venvs(log=print) -> tuple[Path, Path]:
    """(klippy's python, Moonraker's python), each in a virtualenv built once per set of
    requirements (a lock file keeps two sessions from building the same one at once)."""
    key = hashlib.sha256(f"{sys.version}\n{KLIPPY_REQ.read_text()}\n{_moonraker_requirements()}"
                         .encode()).hexdigest()[:16]
    root = Path(tempfile.gettempdir()) / "c5xd-moonraker-venvs" / key
    root.mkdir(parents=True, exist_ok=True)
    import fcntl
    with open(root / ".lock", "w") as lock:
        fcntl.flock(lock, fcntl.LOCK_EX)
        for name, req in (("kv", KLIPPY_REQ.read_text()), ("mv", _moonraker_requirements())):
            venv = root / name
            if (venv / ".built").exists():
                continue
            shutil.rmtree(venv, ignore_errors=True)
            started = time.monotonic()
            subprocess.run([sys.executable, "-m", "venv", str(venv)], check=True)
            (root / f"{name}-req.txt").write_text(req)
            subprocess.run([str(venv / "bin" / "pip"), "install", "-q", "-r",
                            str(root / f"{name}-req.txt")], check=True)
            (venv / ".built").write_text(f"{time.monotonic() - started:.1f} s\n")
            log(f"built {venv} in {time.monotonic() - started:.1f} s")
    return root / "kv" / "bin" / "python", root / "mv" / "bin" / "python"


def free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


class Stack:
    """klippy and Moonraker in ``folder``, started and stopped on their own
    (``start_klippy``/``stop_klippy``, ``start_moonraker``/``stop_moonraker``), on a port of
    their own. The printer config is c5xd's shipped Klipper config (``config/klipper/``) with
    ``[virtual_sdcard]`` pointed at Moonraker's gcodes root."""

    def __init__(self, folder: Path, klipper: Path, moonraker: Path, pythons: tuple[Path, Path],
                 extra_cfg: str = ""):
        self.folder, self.klipper, self.moonraker = folder, klipper, moonraker
        self.kpy, self.mpy = pythons
        self.data = folder / "data"
        for sub in ("config", "gcodes", "logs", "comms"):
            (self.data / sub).mkdir(parents=True, exist_ok=True)
        self.port = free_port()
        self.url = f"http://127.0.0.1:{self.port}"
        self.sock = self.data / "comms" / "klippy.sock"
        self.pty, self.mcu = folder / "printer", folder / "mcu.serial"
        self.klippy_log, self.moonraker_log = folder / "klippy.log", folder / "moonraker.out"
        self.cfg = folder / "printer.cfg"
        # what a Mainsail user's printer.cfg has beside ours: the virtual SD card Moonraker
        # prints from (its gcodes root)
        self.cfg.write_text(PRINTER_CFG.read_text() +
                            f"\n[virtual_sdcard]\npath: {self.data / 'gcodes'}\n" + extra_cfg)
        conf = (moonraker / "example" / "moonraker.conf").read_text()
        conf = conf.replace("DATA", str(self.data)).replace("port: 7125", f"port: {self.port}")
        (self.data / "config" / "moonraker.conf").write_text(conf)
        self.klippy: subprocess.Popen | None = None
        self.server: subprocess.Popen | None = None

    # -- klippy ----------------------------------------------------------------------------
    def start_klippy(self) -> None:
        self.klippy = subprocess.Popen(
            [str(self.kpy), str(self.klipper / "klippy" / "klippy.py"), str(self.cfg),
             "-I", str(self.pty), "-o", str(self.mcu), "-d", str(self.klipper / "out" / "klipper.dict"),
             "-a", str(self.sock), "-l", str(self.klippy_log)],
            stdout=subprocess.DEVNULL, stderr=subprocess.STDOUT, start_new_session=True)

    def stop_klippy(self) -> None:
        _stop(self.klippy)
        self.klippy = None

    # -- Moonraker -------------------------------------------------------------------------
    def start_moonraker(self) -> None:
        out = open(self.moonraker_log, "ab")
        self.server = subprocess.Popen(
            [str(self.mpy), str(self.moonraker / "moonraker" / "moonraker.py"), "-d", str(self.data),
             "-n"], stdout=out, stderr=subprocess.STDOUT, start_new_session=True)
        out.close()

    def stop_moonraker(self) -> None:
        _stop(self.server)
        self.server = None

    def info(self) -> dict | None:
        """Moonraker's /server/info (None while it does not answer)."""
        try:
            return self.get("/server/info")
        except OSError:
            return None

    def get(self, path: str) -> dict:
        with urllib.request.urlopen(self.url + path, timeout=10) as resp:
            return json.load(resp)["result"]

    def post(self, path: str) -> dict:
        req = urllib.request.Request(self.url + path, data=b"", method="POST")
        with urllib.request.urlopen(req, timeout=30) as resp:
            return json.load(resp)["result"]

    def query(self, **objects) -> dict:
        q = "&".join(f"{k}={','.join(v)}" if v else k for k, v in objects.items())
        return self.get(f"/printer/objects/query?{q}")["status"]

    def history(self) -> list[dict]:
        return self.get("/server/history/list?limit=100")["jobs"]

    def klippy_decode(self) -> str:
        """The MCU's command stream so far, decoded by klippy's parsedump.py."""
        proc = subprocess.run([str(self.kpy), str(self.klipper / "klippy" / "parsedump.py"),
                               str(self.klipper / "out" / "klipper.dict"), str(self.mcu)],
                              capture_output=True, text=True, check=True, timeout=120)
        return proc.stdout

    def close(self) -> None:
        self.stop_moonraker()
        self.stop_klippy()


def _stop(proc: subprocess.Popen | None) -> None:
    if proc is not None and proc.poll() is None:
        os.killpg(proc.pid, signal.SIGTERM)
        try:
            proc.wait(30)
        except subprocess.TimeoutExpired:
            os.killpg(proc.pid, signal.SIGKILL)
            proc.wait(10)
