"""Klipper: the toolhead's F covers X/Y/Z and the extra axes follow in the same time (xyz). No
G93/G94. M73 P feeds [display_status] (no R).

Klipper has no extra axes in its config file: a ``[manual_stepper NAME]`` becomes G-code axis B
only once ``MANUAL_STEPPER STEPPER=NAME GCODE_AXIS=B`` has run, and until then B words are
silently ignored (the part never turns). So every job registers its axes after homing, and the
end script releases them (a registered stepper takes no MANUAL_STEPPER MOVE, and registering it
again is refused: "Must unregister axis first"). Registration first releases, so a job after one
whose end never ran (a lost link, a daemon restart) still starts.
"""
from kinematics.flavours import Flavour
from kinematics.motion import Rules


def _rotary(axes) -> list:
    return [a for a in (axes.tilt, axes.rotate) if a is not None]


def stepper_name(axis) -> str:
    """The axis's [manual_stepper NAME]: ``stepper`` in the machine YAML, else its letter."""
    return axis.stepper or axis.letter.lower()


class _Klipper(Flavour):
    def progress(self, percent: int, minutes_left: float) -> str:
        return f"M73 P{percent}"

    def register_axes(self, axes) -> list[str]:
        lines = []
        for a in _rotary(axes):
            name = stepper_name(a)
            limits = f" LIMIT_VELOCITY={a.max_speed:g}" + (
                f" LIMIT_ACCEL={a.max_accel:g}" if a.max_accel is not None else "") + (
                f" INSTANTANEOUS_CORNER_VELOCITY={a.jerk:g}" if a.jerk is not None else "")
            lines += [f"MANUAL_STEPPER STEPPER={name} GCODE_AXIS=",
                      f"MANUAL_STEPPER STEPPER={name} GCODE_AXIS={a.letter.upper()}{limits}"]
        return lines

    def release_axes(self, axes) -> list[str]:
        return [f"MANUAL_STEPPER STEPPER={stepper_name(a)} GCODE_AXIS=" for a in _rotary(axes)]


# a move with no X/Y/Z motion is an extrude-only move to Klipper: from rest to rest
# toolhead.py: X/Y/Z share max_velocity/max_accel (Z also max_z_*), junction deviation from
# square_corner_velocity, minimum_cruise_ratio 0.5; the extruder and each registered
# manual_stepper limit a move by their share of it and a junction by their instantaneous corner
# velocity (1 unless set); a move without X/Y/Z is extrude-only, from rest to rest
MOTION = Rules(length_without_xyz="max", xy_vector=True, junction="deviation", extra_corner=True,
               stops_without_xyz=True, extrude_only_limits=True, accel=3000.0,
               minimum_cruise_ratio=0.5, square_corner_velocity=5.0, rotary_jerk=1.0,
               extrude_jerk=1.0)

FLAVOUR = _Klipper(name="klipper", title="Klipper", feed_model="xyz", inverse_time=False,
                   motion=MOTION,
                   planner_moves=64,          # its lookahead queue
                   bounds_queue_time=True)    # buffer_time_high: 2 s of moves planned ahead
