"""Machine kinematics: part-frame tool-paths in, machine moves and G-code out.

A pure library (no HTTP, no serial). The contract is ``shared/spec/kinematics.md``.

    from kinematics import load_machine, MachineConfigError, KinematicsError
    machine = load_machine("config/e3d-toolchanger.yaml")     # or a dict; validated once
    machine = machine.with_calibration({"c_A": [x, y, z], "u_A": [...], "c_B": [...],
                                        "tool_offsets": {"T1": [x, y, z]}})  # probe results win

    from kinematics.gcode import toolpath_to_gcode
    result = toolpath_to_gcode(toolpath, machine, job_name="job", mesh=None,
                               allow_collision=False, flavour=None, placement=None)
    result.text     # G-code (str)
    result.report   # dict: subdivision.worst_deviation_mm, feed.clamped_moves, time_s,
                    #       filament_mm, collision {checked_poses, first}, warnings ...

    from kinematics.verify import verify_gcode
    verify_gcode(mesh, machine, gcode_text, layer_height=0.2, toolpath=None)
        -> {"ok": bool, "checks": {...}, figures ...}

``toolpath`` is the tool-path file's dict (``shared/spec/interfaces.md``); ``placement`` is the
job's rigid 4x4 part -> platter transform (identity by default); ``mesh`` a trimesh.Trimesh in
the part frame, used for the collision check and the safe swing height.

Errors: MachineConfigError (bad config: names the option) and KinematicsError (unreachable
pose, limits, collision: names the path and point); both are ValueErrors.

Layout: ``config`` (schema), ``machine`` (a validated machine), ``kinds/`` (one module per
machine kind: inverse, forward, limits), ``flavours/`` (one module per firmware), ``toolpath``
(reading), ``plan`` (IK, subdivision, feed, extrusion, travel), ``gcode`` (writing),
``collision``, ``gcode_parse`` and ``verify`` (replay, independent of the writer), ``urdf``.
"""
from kinematics.errors import KinematicsError, MachineConfigError
from kinematics.machine import Machine, load_machine

__all__ = ["KinematicsError", "Machine", "MachineConfigError", "load_machine"]
