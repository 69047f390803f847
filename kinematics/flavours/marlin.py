"""Marlin 2.1 multi-axis build (AXIS4_NAME/AXIS5_NAME). Without ARTICULATED_ROBOT_ARM the
feed covers the linear axes, falling back to the rotary ones for rotation-only moves (as xyz).
No G93. M73 P/R shows progress on the LCD.

Its motion planner (Marlin's documented rules, Configuration.h and M201/M203/M204/M205; no
Marlin runs here to check it against, and OctoPrint's VirtualPrinter, Marlin-like, plans no
motion: a move sleeps a tenth of its largest axis change over F): every axis has its own max feedrate and acceleration, each holding a move to its share
of it; printing and travel accelerations (M204 P/T); junction deviation (JUNCTION_DEVIATION_MM,
0.013 mm) over the X/Y/Z direction (a rotation-only move's rotary one); look-ahead over the
block buffer (BLOCK_BUFFER_SIZE 16): a move must be able to stop by the end of the 16 queued.
Defaults where the machine YAML is silent: DEFAULT_ACCELERATION 3000 mm/s²,
DEFAULT_MAX_ACCELERATION 3000/3000/100/10000 (X/Y/Z/E), E 25 mm/s."""
from kinematics.flavours import Flavour
from kinematics.motion import Rules

MOTION = Rules(length_without_xyz="norm", junction="marlin", lookahead=16, accel=3000.0,
               z_accel=100.0, junction_deviation=0.013, extrude_speed=25.0, extrude_accel=10000.0)

FLAVOUR = Flavour(name="marlin", title="Marlin", feed_model="xyz", inverse_time=False,
                  motion=MOTION)
