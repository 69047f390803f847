"""Marlin 2.1 multi-axis build (AXIS4_NAME/AXIS5_NAME). Without ARTICULATED_ROBOT_ARM the
feed covers the linear axes, falling back to the rotary ones for rotation-only moves (as xyz).
No G93. M73 P/R shows progress on the LCD."""
from kinematics.flavours import Flavour

FLAVOUR = Flavour(name="marlin", title="Marlin", feed_model="xyz", inverse_time=False)
