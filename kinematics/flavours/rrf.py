"""RepRapFirmware 3.5+ (Duet): the reference firmware. Rotary axes (M584 ... R1) follow the NIST
rule for F, so F covers X/Y/Z only; G93 inverse-time feed is supported; M73 sets progress.

Its motion planner (RRF's documented rules, M201/M203/M204/M566; no RRF runs here to check it
against): every axis, rotary ones too, has its own max speed (M203) and acceleration (M201),
each holding a move to its share of it; printing and travel accelerations (M204 P/T); a junction
is as fast as lets every axis's speed change by no more than its jerk (M566, the
"instantaneous speed change"), with no junction deviation; look-ahead over the moves queued
(its DDA ring, taken as 40). Defaults where the machine YAML is silent: M566 X900 Y900 Z60
E120 mm/min (15, 15, 1, 2 mm/s; 15 deg/s for a rotary axis), M201 500 mm/s² (Z 250)."""
from kinematics.flavours import Flavour
from kinematics.motion import Rules

MOTION = Rules(length_without_xyz="norm", junction="jerk", lookahead=40, accel=500.0,
               z_accel=250.0, linear_jerk=(15.0, 15.0, 1.0), rotary_jerk=15.0, rotary_accel=500.0,
               extrude_jerk=2.0, extrude_speed=20.0, extrude_accel=250.0)

FLAVOUR = Flavour(name="rrf", title="RepRapFirmware", feed_model="xyz", inverse_time=True,
                  motion=MOTION, planner_moves=64)   # the move ring: 40 (Duet 2) to 60 (Duet 3)
