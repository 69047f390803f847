"""Probing the real part: the routine that touches a job's probe points and turns the touches
into contact points in the nominal part frame, for ``slicing.registration`` to fit.

For each point of a :class:`slicing.probe_plan.ProbePlan` (part frame, with its outward
normal) the rotary axes turn the part so the normal points up the tool axis (machine +Z), the
inverse kinematics of the nozzle-normal tool-path (``machine.kinematics.inverse``); the probe
then comes down on it along -Z from ``approach`` above the nominal surface and may go
``overtravel`` past it. A touch at machine Z ``z`` under that pose is, by forward kinematics
(``unplace``, then the inverse of the job's placement), a contact point in the nominal part
frame; a probe that goes the whole way without touching is a NaN row: the part is missing
there, or more than ``overtravel`` below where the mesh says it is.

Travel between points is the calibration routines' way, made safe for a part standing on the
platter: up to ``safe_z`` (above anything within the part's reach in every orientation, the
kinematics' ``swing_height``), then the rotary axes, then X/Y, then down to the approach point.
The probe poses themselves (approach to overtravel) are checked against the head's solids with
the collision model (``kinematics.collision.check_poses``); a point whose probe would put the
head into the part or the platter is left out before any move is made.

Geometry is plain numpy (run in a thread: 60 points are microseconds of it); the probing is a
coroutine over a :class:`c5xd.link.PrinterLink`, run on the link's own thread as calibration's
routines are.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from c5xd.link.protocol import parse_position

APPROACH_MM = 4.0      # above the nominal surface, along its normal, where a probe starts
OVERTRAVEL_MM = 3.0    # past it: "more than a few millimetres off" is no part there
PROBE_FEED = 300.0     # mm/min coming down on the part
TRAVEL_FEED = 3000.0
SAFE_MARGIN_MM = 10.0  # above the swing height, for the probe's body


class ProbingError(ValueError):
    """The part cannot be probed as planned (no probe tool, unreachable, no touch at all)."""


@dataclass
class ProbeMoves:
    """Where each probe goes: model poses (n, 5) with the tip on the nominal point, their
    firmware values, the machine Z a probe starts at and the Z it may go down to."""
    index: np.ndarray         # rows of the plan kept (a colliding probe is left out)
    poses: np.ndarray
    firmware: np.ndarray
    z_start: np.ndarray
    z_end: np.ndarray
    safe_z: float
    left_out: list            # (plan row, why) of points not probed


def placed(points: np.ndarray, placement: np.ndarray) -> np.ndarray:
    T = np.asarray(placement, float)
    return np.asarray(points, float) @ T[:3, :3].T + T[:3, 3]


def unplaced(points: np.ndarray, placement: np.ndarray) -> np.ndarray:
    T = np.asarray(placement, float)
    return (np.asarray(points, float) - T[:3, 3]) @ T[:3, :3]


def probe_moves(machine, placement, points, normals, *, mesh=None, approach: float = APPROACH_MM,
                overtravel: float = OVERTRAVEL_MM) -> ProbeMoves:
    """The probe moves for plan points (part frame) on a part placed by ``placement`` (4x4)."""
    kin = machine.kinematics
    T = np.asarray(placement, float)
    p_P = placed(points, T)
    n_P = np.asarray(normals, float) @ T[:3, :3].T
    n_P /= np.linalg.norm(n_P, axis=1, keepdims=True)
    # each point on its own: a probe is a move of its own, no path continuity to keep
    poses = kin.inverse(p_P, n_P, path_starts=np.arange(len(p_P)),
                        where=lambda i: f"probe point {i} at {np.round(points[i], 3).tolist()}")
    bad, why = kin.check_limits(poses)
    left_out = []
    keep = np.ones(len(poses), bool)
    while bad is not None:      # out of travel: that point is not probed, the others are
        keep[bad] = False
        left_out.append((int(bad), f"out of the machine's travel ({why})"))
        rest = np.flatnonzero(keep)
        if not len(rest):
            break
        b, why = kin.check_limits(poses[rest])
        bad = None if b is None else int(rest[b])
    if mesh is not None and machine.config.head.solids:
        from kinematics.collision import check_poses
        # where the probe starts and where it touches (past that its tip is in the part,
        # by design, and stops there)
        up = poses.copy()
        up[:, 2] += approach
        hits = check_poses(machine, np.vstack([up, poses]), mesh, T)
        for row in sorted({int(i) % len(poses) for i in hits}):
            if keep[row]:
                keep[row] = False
                left_out.append((row, "the head would touch the part or the platter there"))
    radius = float(np.linalg.norm(p_P, axis=1).max()) if mesh is None else \
        float(np.linalg.norm(placed(np.asarray(mesh.vertices), T), axis=1).max())
    z_max = float(machine.config.axes.z.max)
    safe_z = min(z_max, kin.swing_height(radius) + SAFE_MARGIN_MM)
    k = np.flatnonzero(keep)
    if not len(k):
        raise ProbingError("no probe point can be reached: " +
                           "; ".join(f"point {i}: {w}" for i, w in left_out[:5]))
    # fewest turns: points in order of tilt, then rotation
    fw = kin.to_firmware(poses[k])
    order = np.lexsort((np.round(fw[:, 4], 1), np.round(fw[:, 3], 1)))
    k = k[order]
    z_start = poses[k, 2] + approach
    if (z_start > safe_z).any():
        raise ProbingError(f"a probe would start above the safe travel height ({safe_z:.1f} mm)")
    return ProbeMoves(index=k, poses=poses[k], firmware=kin.to_firmware(poses[k]),
                      z_start=z_start, z_end=poses[k, 2] - overtravel, safe_z=safe_z,
                      left_out=left_out)


def probing_seconds(machine, moves: ProbeMoves, feed: float = PROBE_FEED) -> float:
    """How long the probing takes on the machine at its axes' speed limits (each move as long
    as its slowest axis, the travel feed capping the linear axes, the probe's descent at its
    feed the whole way to the touch): the routine's own moves, from the safe height back to it."""
    kin = machine.kinematics
    limit = np.minimum(kin.max_speeds, np.where(kin.rotary, np.inf, TRAVEL_FEED / 60.0))
    fw = moves.firmware
    prev = np.r_[fw[0, :3], np.zeros(fw.shape[1] - 3)]
    prev[2] = moves.safe_z
    total = 0.0
    for i, q in enumerate(fw):
        up = prev.copy()
        up[2] = moves.safe_z
        turned = np.r_[up[:3], q[3:]]
        over = np.r_[q[:2], moves.safe_z, q[3:]]
        start = np.r_[q[:2], moves.z_start[i], q[3:]]
        for a, b in ((prev, up), (up, turned), (turned, over), (over, start)):
            total += float(np.max(np.abs(b - a) / limit))
        total += 2.0 * (moves.z_start[i] - moves.poses[i, 2]) / (feed / 60.0)   # down, back up
        prev = start
    return total


def contact_points(machine, placement, poses: np.ndarray, z_touch: np.ndarray) -> np.ndarray:
    """Touches (machine Z under each pose; NaN: none) -> contact points in the nominal part
    frame (NaN rows where there was no touch)."""
    x = np.array(poses[:, :3], float, copy=True)
    x[:, 2] = z_touch
    p_P = machine.kinematics.unplace(x, poses)
    out = unplaced(p_P, placement)
    out[~np.isfinite(z_touch)] = np.nan
    return out


def _f(v: float) -> str:
    return f"{v:.4f}"


async def run_probe_moves(link, moves: ProbeMoves, *, letters: str, probe_tool: int,
                          feed: float = PROBE_FEED, on_probe=None) -> np.ndarray:
    """Touch every point of ``moves`` with the probe tool; machine Z of each touch (NaN: the
    probe went to its end without touching). Leaves the probe at the safe height. ``letters``:
    the machine's axis letters, linear first, then tilt and rotation."""
    lx, ly, lz = letters[:3]
    rotary = letters[3:5]
    zs = np.full(len(moves.poses), np.nan)
    await link.command("G90")
    await link.command(f"G0 {lz}{_f(moves.safe_z)} F{TRAVEL_FEED:g}")
    await link.command(f"T{int(probe_tool)}")
    for i, fw in enumerate(moves.firmware):
        await link.command(f"G0 {lz}{_f(moves.safe_z)} F{TRAVEL_FEED:g}")
        if rotary:
            await link.command("G0 " + " ".join(f"{a}{_f(v)}" for a, v in zip(rotary, fw[3:5]))
                               + f" F{TRAVEL_FEED:g}")
        await link.command(f"G0 {lx}{_f(fw[0])} {ly}{_f(fw[1])} F{TRAVEL_FEED:g}")
        await link.command(f"G0 {lz}{_f(moves.z_start[i])} F{TRAVEL_FEED:g}")
        await link.command("M400")
        lines = await link.command(f"G38.2 {lz}{_f(moves.z_end[i])} F{feed:g}")
        failed = any(line.lower().startswith("error") for line in lines)
        z = None
        for line in await link.command("M114"):
            pos = parse_position(line)
            if pos:
                z = pos[lz]
        if not failed and z is not None and z > moves.z_end[i] + 1e-4:
            zs[i] = z
        await link.command(f"G0 {lz}{_f(moves.z_start[i])} F{TRAVEL_FEED:g}")
        if on_probe is not None:
            on_probe(i + 1, len(moves.poses))
    await link.command(f"G0 {lz}{_f(moves.safe_z)} F{TRAVEL_FEED:g}")
    if rotary:
        await link.command("G0 " + " ".join(f"{a}0" for a in rotary) + f" F{TRAVEL_FEED:g}")
    return zs


def probe_tool(machine) -> int:
    """The machine config's probe tool (a tool of kind ``probe``)."""
    tool = next((t for t in machine.config.tools if t.kind == "probe"), None)
    if tool is None:
        raise ProbingError("the machine config has no probe tool (a tool of kind: probe): "
                           "registration needs one")
    return int(tool.number)


# ---- in a worker process (c5xd/jobs/workers.py): errors come back as data ---------------------
MAX_PROBES = 60


def prepare_probing(job_dir: str, mesh_path: str, settings: dict, machine, calibration,
                    job_name: str, sim_part: str | None, simulated: bool,
                    max_points: int = MAX_PROBES) -> dict:
    """A job's probe plan (``slicing.probe_plan.plan_probes``), its probe moves on the
    calibrated machine, the part's placement, the start script's lines (homing, heating), the
    probe tool, and on the simulator the real part placed in the platter frame (``sim_part``,
    or the job's mesh)."""
    try:
        from pathlib import Path
        from c5xd.jobs.slicer import job_placement
        from kinematics.gcode import start_lines
        from slicing import SliceSettings, load_boundary, load_mesh
        from slicing.io import UNITS
        from slicing.probe_plan import plan_probes
        if calibration:
            machine = machine.with_calibration(calibration)
        parsed = SliceSettings.parse(settings)
        machine = machine.with_job(parsed.tool, parsed.material)
        mesh = load_mesh(mesh_path, units=parsed.units)
        loops = [l * UNITS[parsed.units] for l in load_boundary(str(Path(job_dir) / "boundary.json"))]
        T, _, _, _ = job_placement(Path(job_dir), parsed, mesh, machine)
        tool = probe_tool(machine)
        plan = plan_probes(mesh, loops, max_points=max_points)
        moves = probe_moves(machine, T, plan.points, plan.normals, mesh=mesh)
        out = {"plan": plan, "moves": moves, "placement": np.asarray(T, float),
               "start": start_lines(machine, job_name), "probe_tool": tool, "sim_part": None,
               "machine_seconds": probing_seconds(machine, moves)}
        if simulated:
            real = load_mesh(sim_part, units=parsed.units, process=False) if sim_part else mesh
            out["sim_part"] = (placed(np.asarray(real.vertices, float), T),
                               np.asarray(real.faces, np.int64))
        return out
    except ValueError as exc:       # the libraries' user-facing errors, RegistrationError too
        return {"error": " ".join(str(exc).split())}


def fit_probed(plan, moves: ProbeMoves, machine, calibration, placement, z_touch,
               mesh_path: str, units: str) -> dict:
    """The touches fitted (``slicing.registration.fit_registration``): the registration as
    JSON, its report, and for the dashboard the probed points with their deviation along the
    normal and the deviation at every face of the mesh (in the mesh's face order)."""
    try:
        from slicing import load_mesh
        from slicing.registration import fit_registration
        if calibration:
            machine = machine.with_calibration(calibration)
        measured = np.full((len(plan.points), 3), np.nan)
        measured[moves.index] = contact_points(machine, placement, moves.poses, z_touch)
        reg = fit_registration(plan, measured)
        normals = np.asarray(plan.normals, float)
        along = np.einsum("ij,ij->i", measured - np.asarray(plan.points, float), normals)
        mesh = load_mesh(mesh_path, units=units, process=False)
        centres = np.asarray(mesh.vertices, float)[np.asarray(mesh.faces)].mean(axis=1)
        moved = reg.apply_points(centres) - centres
        face_dev = np.einsum("ij,ij->i", moved, np.asarray(mesh.face_normals, float))
        return {"json": reg.to_json(), "report": reg.report(),
                "points": np.where(np.isfinite(measured), measured, None).tolist(),
                "nominal": np.asarray(plan.points, float).tolist(),
                "deviation_mm": [None if not np.isfinite(v) else round(float(v), 4) for v in along],
                "face_deviation_mm": np.round(face_dev, 4).tolist()}
    except ValueError as exc:
        return {"error": " ".join(str(exc).split())}
