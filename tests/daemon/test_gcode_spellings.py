"""G-code spelt without spaces, in lower case or with ``+`` signs prints, pauses, resumes and is
estimated exactly as the spaced spelling is: through the real daemon on the simulator, judged
by what the firmware did and what the printer's status says."""
from __future__ import annotations

import pytest

from .conftest import pause_print, wait_until

HEAD = ["G21", "G90", "M83", "G28"]


def _moves(n: int, spell) -> list[str]:
    """n moves on the platter top of the E3D machine (machine Z 52), four decimals (finer than an
    M114 report), the rotary axes set by the file."""
    return [spell((i % 40) + 0.1234, ((i * 7) % 40) + 0.5678, i) for i in range(n)]


SPELLINGS = {
    "compact": lambda x, y, i: f"g1x{x:.4f}y{y:.4f}z53a0b0{'e.05' if i else ''}f3000",
    "plus signs": lambda x, y, i: f"G1 X+{x:.4f} Y+{y:.4f} Z+53.0 A+0 B+0{' E+.05' if i else ''} F+3000",
}


@pytest.mark.parametrize("spelling", list(SPELLINGS))
def test_a_pause_in_a_compact_or_signed_file_resumes_exactly_where_it_paused(daemon, spelling):
    daemon.wait_connected()
    sim = daemon.server.printer.sim
    # a firmware whose M114 names only X Y Z E (Klipper's form): A and B must come from the
    # file's own words, and the position the pause saves from them, to the last decimal
    klipper_m114 = (lambda pos: f"X:{pos['X']:.3f} Y:{pos['Y']:.3f} Z:{pos['Z']:.3f} "
                                f"E:{pos['E']:.3f}")
    daemon.loop.call_soon_threadsafe(setattr, sim.firmware.dialect, "position", klipper_m114)
    moves = _moves(20000, SPELLINGS[spelling])
    body = ("\n".join(HEAD + moves) + "\n").encode()
    job = daemon.post("/api/jobs", files={"gcode": ("spelt.gcode", body)}).json()
    daemon.wait_state(job["id"], "printing")
    daemon.wait_line(40)
    pause_print(daemon)
    assert daemon.post("/api/printer/resume").status_code == 200
    line = daemon.get("/api/c5xd/printer").json()["job"]["line"]
    daemon.wait_line(line + 20)
    assert daemon.post(f"/api/jobs/{job['id']}/cancel").status_code == 202
    daemon.wait_state(job["id"], "cancelled")

    ours = set(moves)
    log = list(sim.log)
    at = [i for i, e in enumerate(log) if e.cmd in ours]
    # the pause: the two job moves with the lift between them
    k, j = next((a, b) for a, b in zip(at, at[1:])
                if any(e.after[2] > e.before[2] + 1 for e in log[a + 1:b]))
    assert max(e.after[2] for e in log[k + 1:j]) > log[k].after[2] + 1     # it lifted clear
    # the job goes on from exactly the pose it left: X Y Z and both rotary axes
    assert log[j].before[:5] == log[k].after[:5], (log[k].cmd, log[j].cmd)


def test_progress_reads_a_compact_file_as_the_spaced_one(make_daemon):
    speed = 20.0
    d = make_daemon(**{"simulator.speed": speed})
    d.wait_connected()
    # from home (X-20 Y-10 Z0: each axis's min) down to the platter top, then 2,000 moves of
    # 1 mm, all at 10 mm/s, as RepRapFirmware plans them (500 mm/s², a reversal at the 7.5 mm/s
    # its 15 mm/s jerk allows): 208.2 s planned, 10.4 s on a simulator 20 times faster (time
    # enough for the estimate to be built)
    spaced = HEAD + ["G1 X0 Y0 Z53 F600"] + [f"G1 X{i % 2} Y0 E0.01" for i in range(2000)]
    compact = [line.replace(" ", "") for line in spaced]
    planned = {}
    for name, lines in (("spaced", spaced), ("compact", compact)):
        job = d.post("/api/jobs", files={"gcode": (f"{name}.gcode", "\n".join(lines) + "\n")}).json()
        d.wait_state(job["id"], "printing")

        def estimate():
            status = d.get("/api/c5xd/printer").json()["job"]
            return status and status["estimate"] == "planned" and status
        status = wait_until(estimate, f"the {name} job's planned estimate", 60)
        planned[name] = status["planned_s"]
        assert status["time_left"] is not None
        d.post(f"/api/jobs/{job['id']}/cancel")
        d.wait_state(job["id"], "cancelled")
    assert planned["compact"] == planned["spaced"]
    assert planned["spaced"] == pytest.approx(208.2 / speed, abs=0.051)
