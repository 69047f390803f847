"""Printing on the part that is there: the buzzer's layer on deviated real parts, without and
with registration (issue 25).

    python benchmarks/bench_registration.py [--cases NAME,...] [--layers 2] [--daemon]

Each case builds a real part from the buzzer example (examples/buzzer/): moved, tilted about
the part frame's origin (the middle of its base), warped (the top bent by up to the amount
given, growing with height so the base still sits on the platter), combinations, one touch on
a burr, and a part that is not the buzzer. It plans the probe points on the nominal mesh,
touches the real part by a ray along each probe direction (the simulator's probe: first hit
from 3 mm above along -normal, 6 mm of travel, 3 µm repeatable noise along the ray), fits the
registration, slices the layer on the corrected surface (``slicing.registration``), writes the
G-code on the machine with the job's nominal placement (as ``c5xd.jobs.slicer.slice_job``
does), and measures from that G-code by forward kinematics the nozzle tip's height above the
REAL part along the real surface's normal (the distance to its closest point, signed), against
the height asked for (the layer height, plus the layers below for a skin's upper layers).

Printed per case: tip-height error |height - asked| at the median, p99 and max, before
(sliced on the nominal mesh, as without registration) and after; probe count; plan and fit
time. The bar (issue 25): after, p99 <= 0.03 mm and median <= 0.01 mm, at most 60 probes, the
wrong part refused before anything is sliced. Exit status 1 when a bar is missed.

``--daemon`` runs the same through a real daemon on the simulator instead: per case a
``c5xd --simulate --sim-part FILE`` (the deviated part written to a file), calibrated to the
simulated machine's true axes (what calibration would find), a job of the example with
``"registration": "probe"`` submitted and printed to the end (the probing before the first
layer is the daemon's: its plan, its probe moves, its touches by forward kinematics); then the
job's G-code (``files/gcode``: what was printed) and the one sliced on the mesh
(``files/nominal``) are measured against the real part as above, on the daemon's calibrated
machine model. A wrong part must leave the job failed with nothing extruded.
"""
from __future__ import annotations

import argparse
import json
import sys
import time
from pathlib import Path

import numpy as np
import trimesh

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from kinematics import load_machine  # noqa: E402
from kinematics.gcode import toolpath_to_gcode  # noqa: E402
from kinematics.gcode_parse import parse_gcode  # noqa: E402
from kinematics.placement import resolve_placement  # noqa: E402
from kinematics.replay import model_moves  # noqa: E402
from kinematics.rotation import apply  # noqa: E402
from kinematics.toolpath import placement_matrix  # noqa: E402
from kinematics.verify import require_verified  # noqa: E402
from slicing import SliceSettings, load_boundary, load_mesh, slice_surface  # noqa: E402
from slicing.errors import RegistrationError  # noqa: E402
from slicing.rays import first_hits  # noqa: E402
from slicing.probe_plan import plan_probes  # noqa: E402
from slicing.registration import _rot, corrected_inputs, fit_registration  # noqa: E402
from slicing.surface import Surface  # noqa: E402

EXAMPLE = ROOT / "examples" / "buzzer"
STANDOFF, TRAVEL, NOISE = 3.0, 6.0, 0.003   # mm: the probe's approach, its reach, its repeatability
BAR_P99, BAR_MEDIAN, BAR_PROBES = 0.03, 0.01, 60
REGION_Z = 12.49   # mm: the buzzer's boundary runs round the dome at this height
TILT_AXIS = np.array([0.3, 1.0, 0.0]) / np.linalg.norm([0.3, 1.0, 0.0])   # tips the top towards +x

CASES = {
    "shift 0.3": dict(shift=(0.3, 0.0, 0.0)),
    "shift 0.3 xyz": dict(shift=(0.2, -0.15, 0.17)),
    "tilt 0.6": dict(tilt=0.6),
    "warp 0.15": dict(warp=0.15),
    "shift+tilt": dict(shift=(0.3, 0.0, 0.0), tilt=0.6),
    "shift+tilt+warp": dict(shift=(0.3, 0.0, 0.0), tilt=0.6, warp=0.15),
    "... and a burr": dict(shift=(0.3, 0.0, 0.0), tilt=0.6, warp=0.15, burr=0.4),
    "wrong part: taller dome": dict(wrong="taller"),
    "wrong part: no dome": dict(wrong="flat"),
}


def deviated(mesh: trimesh.Trimesh, shift=(0.0, 0.0, 0.0), tilt=0.0, warp=0.0, wrong=None, **_):
    """The real part, in the nominal part frame."""
    v = np.asarray(mesh.vertices, dtype=np.float64).copy()
    top = v[:, 2].max()
    if warp:
        # the part cooled unevenly: its top bent, a lopsided saddle across the dome, growing
        # with height (the base stays flat on the platter), `warp` mm at most over the region
        x, y = v[:, 0] / 20.0, v[:, 1] / 20.0
        bend = (v[:, 2] / top) ** 2 * (0.7 * x * x - 0.3 * y * y + 0.4 * x * y)
        v[:, 2] += warp * bend / np.abs(bend[v[:, 2] >= REGION_Z]).max()
    if wrong == "taller":
        # another part with the same footprint: its dome a millimetre and a half higher
        dome = v[:, 2] > 11.0
        v[dome, 2] = 11.0 + (v[dome, 2] - 11.0) * (1.0 + 1.5 / (top - 11.0))
    elif wrong == "flat":
        # the lid before its dome was printed: flat at the boundary's height
        v[:, 2] = np.minimum(v[:, 2], REGION_Z)
    if tilt:
        v = v @ _rot(np.radians(tilt) * TILT_AXIS).T
    v += np.asarray(shift, dtype=np.float64)
    return trimesh.Trimesh(v, np.asarray(mesh.faces), process=False)


def probe(real: trimesh.Trimesh, points: np.ndarray, normals: np.ndarray, seed: int = 25,
          burr: float = 0.0) -> np.ndarray:
    """Where the probe touches, approaching each point along -normal: NaN where it finds nothing
    within its travel."""
    origin = points + STANDOFF * normals
    face, bary = first_hits(real.vertices, real.faces, origin, -normals)
    hit = np.einsum("ij,ijk->ik", bary, np.asarray(real.triangles)[face.clip(0)])
    travel = np.linalg.norm(hit - origin, axis=1)
    hit[(face < 0) | (travel > TRAVEL)] = np.nan
    rng = np.random.default_rng(seed)
    hit += rng.normal(0.0, NOISE, (len(hit), 1)) * normals
    if burr:   # one touch lands on a burr (or a speck of dust) that stands proud of the surface
        hit[len(hit) // 3] += burr * normals[len(hit) // 3]
    return hit


def gcode_for(mesh, loops, settings: SliceSettings, machine, placement):
    tp = slice_surface(mesh, loops, settings).to_dict()
    res = toolpath_to_gcode(tp, machine, job_name="bench", mesh=mesh, placement=placement)
    return tp, res.text


def tip_heights(real: trimesh.Trimesh, machine, text: str, layer_height: float):
    """Per extruding move: the tip's height above the real surface along its normal, and the
    height asked for there."""
    kin = machine.kinematics
    mv = parse_gcode(text, kin.letters)
    _, end, ix = model_moves(machine, mv)
    tips, _ = kin.forward(end[ix])
    T = placement_matrix(mv.header.get("placement"))
    part = apply(T[:3, :3].T, tips - T[:3, 3])
    surface = Surface(real)
    closest, dist, face, bary = surface.closest(part)
    side = np.sign(np.einsum("ij,ij->i", part - closest, surface.normals_at(face, bary)))
    return side * dist, mv.base[ix] + layer_height


def figures(height, asked) -> dict:
    err = np.abs(height - asked)
    return {"median_mm": float(np.median(err)), "p99_mm": float(np.percentile(err, 99)),
            "max_mm": float(err.max()), "moves": int(len(err))}


def run_on_daemon(names, settings_raw: dict, parsed: SliceSettings, placed, machine) -> bool:
    """The cases through a real daemon on the simulator (see the module's docstring)."""
    import subprocess
    import tempfile

    import requests

    from bench_daemon import start_daemon   # beside this script
    from c5xd.printer.connection import Connection
    from tests.waiting import wait_until

    g = machine.config.geometry
    offsets = {k: [a + b for a, b in zip(getattr(g, k), Connection.SIM_AS_BUILT[k])] for k in ("c_A", "c_B")}
    calibrated = machine.with_calibration(offsets).with_job(parsed.tool, parsed.material)
    settings = {**settings_raw, "registration": "probe"}
    ok = True
    for name in names:
        case = CASES[name]
        if case.get("burr"):   # a touch this script spoils; the simulator's probe touches true
            print(f"\n{name} (daemon): skipped: the simulator's part has no burr to touch")
            continue
        with tempfile.TemporaryDirectory() as state:
            part = Path(state) / "real-part.stl"
            real = deviated(placed, **case)
            real.export(part)
            t0 = time.perf_counter()
            procs, url = start_daemon(state, 200.0, True, extra=("--sim-part", str(part)))
            try:
                wait_until(lambda: requests.get(url + "/api/c5xd/printer", timeout=30).json(),
                           "the simulator connected", 60, until=lambda s: s["connection"] == "connected")
                assert requests.post(url + "/api/calibration", json={"offsets": offsets},
                                     timeout=60).status_code == 201
                files = {"mesh": ("buzzer.stl", (EXAMPLE / "buzzer.stl").read_bytes()),
                         "boundary": ("boundary.json", (EXAMPLE / "boundary.json").read_bytes()),
                         "settings": (None, json.dumps(settings))}
                resp = requests.post(url + "/api/jobs", files=files, timeout=120)
                resp.raise_for_status()
                job_id = resp.json()["id"]
                job = wait_until(lambda: requests.get(f"{url}/api/jobs/{job_id}", timeout=30).json(),
                                 f"job {job_id} sliced", 600, until=lambda j: j["state"] in ("ready", "failed"))
                if job["state"] == "ready":   # the queue waits for a start (queue.autostart: false)
                    requests.post(f"{url}/api/jobs/{job_id}/start", timeout=60).raise_for_status()
                job = wait_until(lambda: requests.get(f"{url}/api/jobs/{job_id}", timeout=30).json(),
                                 f"job {job_id} printed", 1200,
                                 until=lambda j: j["state"] in ("done", "failed", "cancelled"))
                seconds = time.perf_counter() - t0
                if case.get("wrong"):
                    refused = job["state"] == "failed" and "registration" in (job.get("reason") or "")
                    ok &= refused
                    print(f"\n{name} (daemon): {'refused' if refused else 'NOT refused'} "
                          f"({job['state']}): {job.get('reason')}")
                    continue
                if job["state"] != "done":
                    ok = False
                    print(f"\n{name} (daemon): the job ended {job['state']}: {job.get('reason')}")
                    continue
                reg = job["report"]["registration"]
                printed = requests.get(f"{url}/api/jobs/{job_id}/files/gcode", timeout=60).text
                nominal = requests.get(f"{url}/api/jobs/{job_id}/files/nominal", timeout=60).text
            finally:
                for p in procs:   # a daemon stopping as it is told to, then made to
                    p.terminate()
                    try:
                        p.wait(timeout=30)
                    except subprocess.TimeoutExpired:
                        p.kill()
                        p.wait()
        h = float(settings["layer_height"])
        before = figures(*tip_heights(real, calibrated, nominal, h))
        after = figures(*tip_heights(real, calibrated, printed, h))
        probes = int(reg.get("probes", reg["points"]))
        passed = after["p99_mm"] <= BAR_P99 and after["median_mm"] <= BAR_MEDIAN and probes <= BAR_PROBES
        ok &= passed
        print(f"\n{name} (daemon, {seconds:.0f} s in all): {probes} probes ({reg.get('left_out')} left out), "
              f"probing {reg.get('probe_seconds')} s on the simulator ({reg.get('probe_seconds_machine')} s "
              f"at the machine's own speeds), registration {reg.get('seconds')} s; shift "
              f"{reg['shift_mm']} mm, rotation {reg['rotation_deg']}°, deviation up to "
              f"{reg['deviation_max_mm']} mm, leave-one-out rms {reg['rms_mm']} mm")
        print(f"  tip height error  nominal G-code: median {before['median_mm']:.4f}  p99 {before['p99_mm']:.4f}  "
              f"max {before['max_mm']:.4f} mm")
        print(f"                    printed G-code: median {after['median_mm']:.4f}  p99 {after['p99_mm']:.4f}  "
              f"max {after['max_mm']:.4f} mm   ({after['moves']} moves; {'passes' if passed else 'MISSES'} the bar)")
    return ok


def main() -> int:
    ap = argparse.ArgumentParser()
    ap.add_argument("--cases", default=",".join(CASES), help="comma-separated case names")
    ap.add_argument("--layers", type=int, default=1, help="skin layers (each measured on the real part)")
    ap.add_argument("--machine", default=str(ROOT / "config" / "e3d-toolchanger.yaml"))
    ap.add_argument("--json", help="write the figures here too")
    ap.add_argument("--daemon", action="store_true",
                    help="through a real daemon on the simulator (c5xd --simulate --sim-part)")
    args = ap.parse_args()
    names = [n.strip() for n in args.cases.split(",") if n.strip()]
    unknown = [n for n in names if n not in CASES]
    if unknown:
        ap.error(f"unknown case(s) {unknown}; known: {list(CASES)}")

    settings = SliceSettings.parse({**json.loads((EXAMPLE / "settings.json").read_text()), "layers": args.layers})
    machine = load_machine(args.machine).with_job(settings.tool, settings.material)
    nominal = load_mesh(EXAMPLE / "buzzer.stl", process=False)   # as slice_files reads it
    loops = load_boundary(EXAMPLE / "boundary.json")
    placed = load_mesh(EXAMPLE / "buzzer.stl")
    placement, _ = resolve_placement(settings.placement, placed.vertices, placed.faces, machine)
    print(f"buzzer, {len(loops)} loop(s), {settings.layers} layer(s) of {settings.layer_height} mm, "
          f"{settings.pattern}; machine {machine.name}")

    if args.daemon:
        raw = {**json.loads((EXAMPLE / "settings.json").read_text()), "layers": args.layers}
        ok = run_on_daemon(names, raw, settings, placed, load_machine(args.machine))
        print(f"\nbar (daemon): p99 <= {BAR_P99} mm, median <= {BAR_MEDIAN} mm, <= {BAR_PROBES} probes, "
              f"the wrong part refused: {'met' if ok else 'NOT met'}")
        return 0 if ok else 1
    t = time.perf_counter()
    _, text_nominal = gcode_for(nominal, loops, settings, machine, placement)
    print(f"sliced on the nominal mesh in {time.perf_counter() - t:.1f} s")
    t = time.perf_counter()
    plan = plan_probes(placed, loops)
    t_plan = time.perf_counter() - t
    print(f"probe plan: {len(plan.points)} points ({int((~plan.inside).sum())} beyond the boundary) "
          f"in {t_plan:.2f} s")

    rows, ok = [], True
    for name in names:
        case = CASES[name]
        real = deviated(placed, **case)
        before = figures(*tip_heights(real, machine, text_nominal, settings.layer_height))
        measured = probe(real, plan.points, plan.normals, burr=case.get("burr", 0.0))
        t = time.perf_counter()
        try:
            reg = fit_registration(plan, measured)
        except RegistrationError as exc:
            t_fit = time.perf_counter() - t
            refused = bool(case.get("wrong"))
            ok &= refused
            print(f"\n{name}: refused in {t_fit * 1000:.0f} ms ({'as it must be' if refused else 'WRONGLY'}): {exc}")
            print(f"  tip height error  without registration: median {before['median_mm']:.4f}  "
                  f"p99 {before['p99_mm']:.4f} mm")
            rows.append({"case": name, "refused": str(exc), "before": before, "fit_s": t_fit})
            continue
        t_fit = time.perf_counter() - t
        if case.get("wrong"):
            ok = False
            print(f"\n{name}: NOT refused: {reg.report()}")
        t = time.perf_counter()
        mesh, real_loops = corrected_inputs(reg, nominal, loops)
        tp, text = gcode_for(mesh, real_loops, settings, machine, placement)
        t_slice = time.perf_counter() - t
        # what the daemon's worker writes must pass its own check, on the corrected surface
        require_verified(mesh, machine, text, layer_height=settings.layer_height, toolpath=tp)
        after = figures(*tip_heights(real, machine, text, settings.layer_height))
        passed = after["p99_mm"] <= BAR_P99 and after["median_mm"] <= BAR_MEDIAN and len(plan.points) <= BAR_PROBES
        ok &= passed
        rows.append({"case": name, "before": before, "after": after, "registration": reg.report(),
                     "plan_s": t_plan, "fit_s": t_fit, "slice_s": t_slice, "passed": passed})
        r = reg.report()
        c = np.asarray(reg.stats["centre"])
        true_shift = np.linalg.norm(c @ _rot(np.radians(case.get("tilt", 0.0)) * TILT_AXIS).T
                                    + np.asarray(case.get("shift", (0.0, 0.0, 0.0))) - c)
        print(f"\n{name}: fit in {t_fit * 1000:.0f} ms: shift {r['shift_mm']:.3f} mm (made "
              f"{true_shift:.3f}), rotation {r['rotation_deg']:.3f}° (made {case.get('tilt', 0.0):g}), "
              f"deviation up to {r['deviation_max_mm']:.3f} mm, touches {r['points']} (outliers "
              f"{r['outliers']}), leave-one-out rms {r['rms_mm']:.4f} mm")
        print(f"  tip height error  before: median {before['median_mm']:.4f}  p99 {before['p99_mm']:.4f}  "
              f"max {before['max_mm']:.4f} mm")
        print(f"                    after:  median {after['median_mm']:.4f}  p99 {after['p99_mm']:.4f}  "
              f"max {after['max_mm']:.4f} mm   ({after['moves']} moves; "
              f"{'passes' if passed else 'MISSES'} the bar)")
    print(f"\nbar: after registration p99 <= {BAR_P99} mm, median <= {BAR_MEDIAN} mm, "
          f"<= {BAR_PROBES} probes, the wrong part refused: {'met' if ok else 'NOT met'}")
    if args.json:
        Path(args.json).write_text(json.dumps(rows, indent=1))
    return 0 if ok else 1


if __name__ == "__main__":
    sys.exit(main())
