"""Klipper with extra G-code axes (manual_stepper ... gcode_axis): the toolhead's F covers
X/Y/Z and the extra axes follow in the same time (xyz). No G93. M73 P feeds display_status."""
from kinematics.flavours import Flavour


class _Klipper(Flavour):
    def progress(self, percent: int, minutes_left: float) -> str:
        return f"M73 P{percent}"


FLAVOUR = _Klipper(name="klipper", title="Klipper", feed_model="xyz", inverse_time=False)
