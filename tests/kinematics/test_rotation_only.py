"""Extrusion moves that rotate with no X/Y/Z motion: counted in the job's report, and where the
flavour stops at each (Klipper), the dwell that costs said there and as few of them left as the
tip path allows."""
from __future__ import annotations

import numpy as np
import pytest

from kinematics import load_machine
from kinematics.gcode import toolpath_to_gcode
from kinematics.rotation_only import rotation_only_report
from tests.kinematics.conftest import machine_path
from tests.kinematics.synthetic import rings

KLIPPER = machine_path("klipper-5axis.yaml")


def test_klipper_takes_a_rotation_only_move_from_rest_to_rest_at_the_stepper_s_acceleration():
    m = load_machine(KLIPPER)
    c = list(m.kinematics.letters).index("C")
    delta = np.zeros((2, len(m.kinematics.letters)))
    delta[:, c] = [10.0, 0.01]          # degrees of C; the YAML: C at 720 deg/s, 3000 deg/s²
    planned = np.array([0.5, 0.0005])
    r = rotation_only_report(delta, np.array([0.01, 0.0001]), np.array([600.0, 600.0]), planned, m)
    # 10 deg at 10 deg/s: accelerate for 1/300 s, cruise, decelerate. 0.01 deg: Klipper's
    # minimum_cruise_ratio 0.5 holds its peak to v² = L·1500 (half of X/Y's 3000 mm/s²), reached
    # at 3000 deg/s² and held for the middle half of the move (not a triangle up to L·3000)
    v = np.sqrt(0.01 * 1500.0)
    small = 2 * v / 3000 + 0.005 / v
    assert r["moves"] == 2 and r["stops_at_each"]
    assert r["firmware_s"] == pytest.approx(10 / 10 + 10 / 3000 + small, abs=1e-3)
    assert r["dwell_s"] == pytest.approx(r["firmware_s"] - planned.sum(), abs=1e-3)


def test_rings_round_the_c_axis_are_rotation_only_and_their_dwell_is_reported():
    """A ring concentric with C is the platter turning under a still nozzle: no neighbour to
    join, so the moves stay, and the report says what Klipper makes of them."""
    m = load_machine(KLIPPER)
    klipper = toolpath_to_gcode(rings(r_max=6.0), m).report
    rrf = toolpath_to_gcode(rings(r_max=6.0), m, flavour="rrf").report
    k, r = klipper["rotation_only"], rrf["rotation_only"]
    assert k["moves"] == r["moves"] > 100
    assert k["stops_at_each"] and not r["stops_at_each"]
    assert r["dwell_s"] == 0 and r["firmware_s"] == r["planned_s"]
    assert k["planned_s"] == pytest.approx(r["planned_s"])
    assert k["firmware_s"] > 3 * k["planned_s"]
    assert k["dwell_s"] == pytest.approx(k["firmware_s"] - k["planned_s"], abs=2e-3)
    assert any(w.startswith(f"{k['moves']} extrusion moves rotate with no X/Y/Z motion: Klipper "
                            f"starts and stops each at zero speed, so the nozzle dwells "
                            f"{k['dwell_s']:.1f} s") for w in klipper["warnings"])
    assert not any("no X/Y/Z motion" in w for w in rrf["warnings"])
