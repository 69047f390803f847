"""G-code for a planned job: header, start/end templates, travel and extrusion moves.

    result = toolpath_to_gcode(toolpath, machine, job_name="buzzer", mesh=mesh)
    result.text    # the G-code
    result.report  # worst mid-segment deviation, feed clamps, time, filament, collisions ...

Extrusion moves are formatted all at once (``kinematics.textcols``); only the few travel moves
around each bead are formatted one by one.
"""
from __future__ import annotations

import json
from dataclasses import dataclass

import numpy as np

from kinematics.collision import check_collisions
from kinematics import gcode_words
from kinematics.errors import KinematicsError
from kinematics.gcode_moves import gcode_seconds
from kinematics.machine import Machine, load_machine
from kinematics.plan import Move, Plan, plan_job
from kinematics.textcols import format_lines
from kinematics.toolpath import placement_matrix

E_DECIMALS = 7  # a 2 µm move near the pole extrudes 0.08 µm of filament: keep 0.1%


@dataclass
class GcodeResult:
    text: str
    report: dict
    plan: Plan


def toolpath_to_gcode(toolpath: dict, machine, *, job_name: str = "job", mesh=None,
                      allow_collision: bool = False, flavour: str | None = None,
                      placement=None) -> GcodeResult:
    machine = load_machine(machine) if not isinstance(machine, Machine) else machine
    if flavour is not None and flavour != machine.flavour.name:
        machine = machine.with_flavour(flavour)
    plan = plan_job(toolpath, machine, placement=placement, mesh=mesh)
    collision = check_collisions(plan, machine, mesh, placement)
    plan.report["collision"] = collision
    if collision["first"] is not None:
        if not allow_collision:
            raise KinematicsError(f"collision at {_collision_text(collision['first'])}; pass "
                                  "allow_collision to write the G-code anyway")
        # written anyway on the user's word: the report and the file's header both keep that word
        collision["allowed"] = True
    writer = _Writer(machine, plan, job_name, placement)
    # The time is the firmware planner's over the file itself (start script, travel from home,
    # every junction): a first text gives it, the second carries it in its header and progress.
    draft = writer.text()
    planned = planned_times(draft, machine, writer.fl.comment_prefix + " path ")
    report = plan.report
    report["estimate"] = {"planner": machine.flavour.name, "feed_only_s": report["time_s"],
                          "feed_only_print_s": report["print_time_s"]}
    report["time_s"], report["print_time_s"] = planned["total_s"], planned["extruding_s"]
    text = writer.text(planned["at_path_s"])
    return GcodeResult(text=text, report=report, plan=plan)


def planned_times(text: str, machine: Machine, path_mark: str) -> dict:
    """The firmware planner's seconds for a G-code text (kinematics/motion.py): the whole file,
    its extruding moves, and the time at each line starting with ``path_mark``."""
    commands, at_mark = [], []
    for _, raw in gcode_words.lines(text):
        if raw.startswith(path_mark):
            at_mark.append(len(commands))
        c = gcode_words.clean(raw)
        if c:
            commands.append(c)
    per, moves, t = gcode_seconds(commands, machine)
    done = np.r_[0.0, np.cumsum(per)]
    return {"total_s": float(done[-1]), "extruding_s": float(t[moves.delta[:, -1] > 0].sum()),
            "at_path_s": done[np.asarray(at_mark, np.int64)].tolist()}


def _collision_text(c: dict) -> str:
    return (f"{c['where']}: head solid {c['solid']!r} hits the {c['with']} "
            f"({c['depth_mm']:.2f} mm deep)")


def _duration(seconds: float) -> str:
    s = int(round(seconds))
    h, m, s = s // 3600, s % 3600 // 60, s % 60
    return (f"{h}h " if h else "") + (f"{m}m " if h or m else "") + f"{s}s"


def template_values(machine: Machine, job_name: str = "job", *, time_s: float = 0.0,
                    filament_mm: float = 0.0) -> dict:
    """The values the start/end templates' placeholders stand for (also the daemon's, when it
    runs the end script after a cancel)."""
    tool, mat = machine.tool, machine.material
    return {
        "job_name": job_name, "flavour": machine.flavour.name, "machine": machine.config.name,
        "tool": tool.name, "tool_number": tool.number,
        "temperature": tool.temperature if tool.temperature is not None else mat.temperature,
        "bed_temperature": mat.bed_temperature, "filament_diameter": mat.filament_diameter,
        "nozzle_diameter": tool.nozzle_diameter, "tool_offset_x": tool.offset[0],
        "tool_offset_y": tool.offset[1], "tool_offset_z": tool.offset[2],
        "estimated_seconds": round(time_s), "filament_mm": round(filament_mm, 2),
        **machine.flavour.axis_fields(machine.config.axes),
    }


def _script(template: str, values: dict, field: str) -> str:
    """A start/end template filled in; the flavour's axis lines (``field``) go at the end where
    the template does not place them itself, so a Klipper machine's own template cannot leave B
    and C unregistered. A line the flavour left empty is dropped."""
    text = template.format_map(values)
    if "{" + field + "}" not in template and values[field]:
        text = text.rstrip("\n") + "\n" + values[field]
    return "\n".join(line for line in text.splitlines() if line.strip())


def start_lines(machine: Machine, job_name: str = "job") -> list[str]:
    """The start script's commands as a job's G-code has them (homing, heating, the job's tool
    and, on Klipper, its extra axes registered): what the daemon runs before probing a part."""
    from kinematics.gcode_words import clean
    text = _script(machine.config.gcode.start, template_values(machine, job_name), "register_axes")
    return [line for line in map(clean, text.splitlines()) if line]


class _Writer:
    def __init__(self, machine: Machine, plan: Plan, job_name: str, placement):
        self.machine, self.plan, self.job = machine, plan, job_name
        self.kin = machine.kinematics
        self.cfg = machine.config
        self.fl = machine.flavour
        self.placement = placement_matrix(placement)
        self.decimals = self.cfg.gcode.decimals
        self.g93 = machine.feed_model == "inverse_time"
        self.f_dec = 4 if self.g93 else 3  # F over a few microns of XYZ is small
        tool = machine.tool
        self.shift = (np.array(tool.offset) if self.cfg.tool_offsets_by == "gcode" else np.zeros(3))

    def _firmware(self, poses: np.ndarray) -> np.ndarray:
        fw = self.kin.to_firmware(np.atleast_2d(poses))
        fw[:, :3] -= self.shift  # the carriage goes where the tip would be, less the offset
        return fw

    def _fields(self):
        r = self.plan.report
        return template_values(self.machine, self.job, time_s=r["time_s"],
                               filament_mm=r["filament_mm"])

    def header(self) -> list[str]:
        r, c = self.plan.report, self.fl.comment_prefix
        tool, mat = self.machine.tool, self.machine.material
        heights = self.plan.points.h
        return [
            f"{c} generated by c5xd kinematics",
            f"{c} job: {self.job}",
            f"{c} machine: {self.cfg.name}",
            f"{c} flavour: {self.fl.name} ({self.fl.title})",
            f"{c} feed model: {self.machine.feed_model}",
            f"{c} estimated printing time (normal mode) = {_duration(r['time_s'])}",
            f";TIME:{round(r['time_s'])}",
            f"{c} filament used [mm] = {r['filament_mm']:.2f}",
            f";Filament used: {r['filament_mm'] / 1000.0:.5f}m",
            f"{c} tool: {tool.name} nozzle {tool.nozzle_diameter:g} mm, filament "
            f"{mat.filament_diameter:g} mm, flow {mat.flow:g}",
            f"{c} layer_height = {float(np.median(heights)):.4g}",
            f"{c} placement: {json.dumps(np.round(self.placement, 12).tolist())}",
            f"{c} worst mid-segment deviation [mm] = {r['subdivision']['worst_deviation_mm']:.5f}",
        ] + self._collision_lines()

    def _collision_lines(self) -> list[str]:
        col = self.plan.report.get("collision", {})
        if not col.get("allowed"):
            return []
        return [f"{self.fl.comment_prefix} WARNING: collision allowed by the user: at "
                f"{_collision_text(col['first'])}"]

    def _travel_blocks(self, blocks: list[list[Move]]) -> list[str]:
        """Each list of travel moves as G-code lines; positions converted all at once."""
        posed = [m for moves in blocks for m in moves if m.pose is not None]
        fw = iter(self._firmware(np.array([m.pose for m in posed]))) if posed else iter(())
        d, letters = self.decimals, self.kin.letters
        out = []
        for moves in blocks:
            lines = []
            for m in moves:
                if m.pose is None:
                    lines.append(f"G1 E{m.e:.5f} F{m.feed:.1f}")
                    continue
                row = next(fw)
                words = (f" {letters[2]}{row[2]:.{d}f}" if m.z_only else
                         "".join(f" {L}{v:.{d}f}" for L, v in zip(letters, row)))
                lines.append(f"G0{words}" + (f" F{m.feed:.1f}" if m.feed > 0 else ""))
            out.append("\n".join(lines))
        return out

    def _beads(self) -> list[str]:
        """Every path's extrusion moves, formatted in one go; one string per path."""
        paths = self.plan.paths
        fw = self._firmware(np.vstack([pp.poses for pp in paths]))
        path_start = np.cumsum([0] + [len(pp.poses) for pp in paths[:-1]])
        is_end = np.ones(len(fw), bool)
        is_end[path_start] = False
        at = np.flatnonzero(is_end)
        ends = np.take(fw, at, axis=0)
        starts = np.take(fw, at - 1, axis=0)  # a word is left out when it does not change
        first = np.zeros(len(ends), bool)
        first[np.cumsum([0] + [len(pp.e) for pp in paths[:-1]])] = True
        scale = 10.0 ** self.decimals
        fields = [(L, ends[:, j], self.decimals, np.rint(ends[:, j] * scale) != np.rint(starts[:, j] * scale))
                  for j, L in enumerate(self.kin.letters)]
        fields.append(("E", np.concatenate([pp.e for pp in paths]), E_DECIMALS, None))
        feed = np.concatenate([pp.feed for pp in paths])
        if self.g93:
            fields.append(("F", feed, self.f_dec, None))  # G93 needs F on every move
        else:
            fv = np.rint(feed * 10.0 ** self.f_dec)
            fields.append(("F", feed, self.f_dec, first | np.r_[True, fv[1:] != fv[:-1]]))
        text, off = format_lines("G1", fields, n=len(ends), offsets=True)
        bounds = off[np.cumsum([0] + [len(pp.e) for pp in paths])]
        return [text[a:b - 1].decode("ascii") for a, b in zip(bounds[:-1], bounds[1:])]

    def text(self, at_path_s: list[float] | None = None) -> str:
        """The G-code; ``at_path_s``: the planned time at each path's start (the planner's),
        for the progress lines (without it, the F-only times of the plan)."""
        c = self.fl.comment_prefix
        values = self._fields()
        # G94 only where the firmware has it: to Klipper it is an unknown command
        parts = ["\n".join(self.header()), _script(self.cfg.gcode.start, values, "register_axes"),
                 "G90\nM83" + ("\nG94" if self.fl.inverse_time else "")]
        total = max(self.plan.report["time_s"], 1e-9)
        elapsed, last_pct = 0.0, -1
        travels = self._travel_blocks([pp.travel for pp in self.plan.paths] + [self.plan.end])
        layers, layer = self.plan.points.layers, None
        n_layers = max((v[0] for v in layers.values()), default=1)
        for k, (pp, beads, travel) in enumerate(zip(self.plan.paths, self._beads(), travels)):
            if at_path_s is not None:
                elapsed = at_path_s[k]
            block = []
            if pp.index in layers and layers[pp.index][0] != layer:
                # read back by verify (kinematics/gcode_parse.py): the layers below lift the surface
                layer, offset = layers[pp.index]
                block.append(f"; layer {layer} of {n_layers}: surface offset {offset:.6g} mm")
            block.append(f"{c} path {pp.index} ({pp.kind})")
            pct = int(100 * elapsed / total)
            if self.cfg.gcode.progress and pct != last_pct:
                block.append(self.fl.progress(pct, (total - elapsed) / 60.0))
                last_pct = pct
            block.append(travel)
            if self.g93:
                block.append("G93")
            parts.append("\n".join(block))
            parts.append(beads)
            if self.g93:
                parts.append("G94")
            elapsed += sum(m.seconds for m in pp.travel) + float(pp.seconds.sum())
        parts.append(travels[-1])
        if self.cfg.gcode.progress:
            parts.append(self.fl.progress(100, 0))
        parts.append(_script(self.cfg.gcode.end, values, "release_axes"))
        return "\n".join(p for p in parts if p) + "\n"
