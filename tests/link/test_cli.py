"""`c5x simulate` and `c5x stream` as a user runs them: two processes, a real pty between them."""
import json
import subprocess
import sys

from tests.link.helpers import plain_job


def _c5x(*args, **kw):
    return subprocess.run([sys.executable, "-m", "clients.cli", *args], capture_output=True,
                          text=True, timeout=120, **kw)


def test_stream_a_file_to_a_simulator_in_another_process(tmp_path):
    gcode = tmp_path / "job.gcode"
    gcode.write_text("; a comment line\n" + "\n".join(f"{l} ; why" for l in plain_job(3000)) + "\n\n")
    sim = subprocess.Popen([sys.executable, "-m", "clients.cli", "simulate", "--dialect", "marlin",
                            "--faults", '{"checksum_errors": 0.02, "seed": 2}'],
                           stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    try:
        port = sim.stdout.readline().strip()
        out = _c5x("stream", str(gcode), "--port", port, "--baud", "115200")
    finally:
        sim.terminate()
        _, err = sim.communicate(timeout=10)
    assert out.returncode == 0, out.stderr
    summary = json.loads(out.stdout)
    assert summary["lines"] == 3000 and summary["state"] == "done"
    assert summary["resends"] > 20 and summary["seconds"] > 0
    assert summary["last_acked_line"] == 3000       # input line index (line 0 is the comment)
    assert json.loads(err.strip().splitlines()[-1])["executed"] >= 3000


def test_stream_errors_are_one_line(tmp_path):
    missing = _c5x("stream", str(tmp_path / "nope.gcode"), "--port", "/dev/ttyUSB9")
    assert missing.returncode == 2 and "nope.gcode" in missing.stderr
    assert len(missing.stderr.strip().splitlines()) == 1
    gcode = tmp_path / "j.gcode"
    gcode.write_text("G28\n")
    noport = _c5x("stream", str(gcode), "--port", "/dev/ttyC5X-absent")
    assert noport.returncode == 2 and "/dev/ttyC5X-absent" in noport.stderr
    assert len(noport.stderr.strip().splitlines()) == 1
    bad = _c5x("simulate", "--faults", '{"checksum_errors": 2}')
    assert bad.returncode == 2 and "checksum_errors" in bad.stderr


def test_stream_to_the_builtin_simulator(tmp_path):
    gcode = tmp_path / "j.gcode"
    gcode.write_text("M104 S200\nM109 S200\nG28\nG1 X5 Y5 F3000\n")
    out = _c5x("stream", str(gcode), "--simulate", "--sim-speed", "50")
    assert out.returncode == 0, out.stderr
    assert json.loads(out.stdout)["lines"] == 4
