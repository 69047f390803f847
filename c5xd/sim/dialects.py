"""How each firmware family words its answers. One class per dialect, the same methods on each;
chosen by name (``DIALECTS[name]``), so a new dialect is a new class, not an ``if`` chain."""
from __future__ import annotations


def _fmt_axes(pos: dict, axes: str, digits: int) -> str:
    return " ".join(f"{a}:{pos[a]:.{digits}f}" for a in axes)


class Marlin:
    name = "marlin"
    advanced_ok = True

    def ok(self, last_n: int, free: int) -> str:
        return f"ok N{last_n} P15 B{free}" if self.advanced_ok else "ok"

    def resend(self, n: int) -> str:
        return f"Resend: {n}"

    def checksum_error(self, last: int) -> str:
        return f"Error:checksum mismatch, Last Line: {last}"

    def line_error(self, last: int) -> str:
        return f"Error:Line Number is not Last Line Number+1, Last Line: {last}"

    def missing_checksum(self, last: int) -> str:
        return f"Error:No Checksum with line number, Last Line: {last}"

    def busy(self) -> str:
        return "echo:busy: processing"

    def boot(self) -> list[str]:
        return ["start", "echo:Marlin 2.1.2 (c5xd simulator)", "echo: Last Updated: 2026"]

    def temperatures(self, temps: dict, tool: int = 0) -> str:
        # Marlin: the active tool as T, the bed, then every hotend by number
        current = temps.get(f"T{tool}") or next(v for k, v in temps.items() if k != "B")
        parts = [f"T:{current[0]:.2f} /{current[1]:.2f}",
                 f"B:{temps['B'][0]:.2f} /{temps['B'][1]:.2f}"]
        parts += [f"{k}:{v[0]:.2f} /{v[1]:.2f}" for k, v in temps.items() if k not in ("B",)]
        return " ".join(parts) + " @:0 B@:0"

    def position(self, pos: dict) -> str:
        return _fmt_axes(pos, "".join(pos), 3) + " Count X:0 Y:0 Z:0"

    def probe(self, x: float, y: float, z: float) -> str:
        return f"Bed X: {x:.3f} Y: {y:.3f} Z: {z:.4f}"

    def unknown(self, cmd: str) -> str:
        return f'echo:Unknown command: "{cmd}"'

    def halted(self) -> str:
        return "Error:Printer halted. kill() called!"

    def probe_failed(self) -> str:
        return "Error:Probing failed"


class RepRapFirmware(Marlin):
    name = "rrf"
    advanced_ok = False

    def resend(self, n: int) -> str:
        return f"rs {n}"

    def checksum_error(self, last: int) -> str:
        return f"Error: Bad checksum, expected line {last + 1}"

    def line_error(self, last: int) -> str:
        return f"Error: Wrong line number, expected line {last + 1}"

    def missing_checksum(self, last: int) -> str:
        return f"Error: Missing checksum, expected line {last + 1}"

    def busy(self) -> str:
        return "busy: processing"

    def boot(self) -> list[str]:
        return ["RepRapFirmware for Duet 3 (c5xd simulator) version 3.5.1"]

    def temperatures(self, temps: dict, tool: int = 0) -> str:
        # one tool: "T:", as RRF says it; several: each by number
        tools = [k for k in temps if k != "B"]
        single = len(tools) == 1
        return " ".join(f"{'T' if single and k != 'B' else k}:{v[0]:.1f} /{v[1]:.1f}"
                        for k, v in temps.items())

    def position(self, pos: dict) -> str:
        axes = "".join(k for k in pos if k != "E")
        return (_fmt_axes(pos, axes, 3) + f" E:{pos['E']:.3f} E0:{pos['E']:.1f}"
                " Count 0 0 0 Machine 0.000 0.000 0.000 Bed comp 0.000")

    def probe(self, x: float, y: float, z: float) -> str:
        return f"G30 S-1: Z probe stopped at height {z:.4f} mm"

    def unknown(self, cmd: str) -> str:
        return f"Warning: {cmd} command is not supported"

    def halted(self) -> str:
        return "Error: Emergency stop, firmware halted"

    def probe_failed(self) -> str:
        return "Error: Z probe was not triggered during probing move"


DIALECTS = {d.name: d for d in (Marlin, RepRapFirmware)}
