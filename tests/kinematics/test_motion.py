"""The motion planner (kinematics/motion.py) against what each firmware's rules give by hand:
a move from rest to rest, a square corner under each junction rule, Klipper's extrude-only
moves, a look-ahead window. (Against the real klippy: tests/klipper/test_planned_time.py.)"""
from __future__ import annotations

import math
from dataclasses import replace

import numpy as np
import pytest

from kinematics.flavours.klipper import MOTION as KLIPPER
from kinematics.flavours.marlin import MOTION as MARLIN
from kinematics.flavours.rrf import MOTION as RRF
from kinematics.motion import Limits, plan


def machine(rules, accel=1000.0, mcr=0.0, **over) -> Limits:
    """X Y Z B C E, every axis fast enough not to matter unless a test says."""
    speed = np.array([300.0, 300.0, 300.0, 1e6, 1e6, 1e6])
    acc = np.array([accel, accel, accel, 1e9, 1e9, 1e9])
    jerk = np.array([15.0, 15.0, 15.0, 1e6, 1e6, 1e6])
    for key, value in over.items():
        {"speed": speed, "accel": acc, "jerk": jerk}[key[:key.index("_")]][
            "XYZBCE".index(key[-1])] = value
    return Limits(letters=tuple("XYZBCE"), rotary=np.array([0, 0, 0, 1, 1, 0], bool),
                  max_speed=speed, max_accel=acc, jerk=jerk, accel=accel, travel_accel=accel,
                  square_corner_velocity=5.0, minimum_cruise_ratio=mcr, junction_deviation=0.013,
                  rules=rules)


def moves(*rows):
    d = np.array([list(r) + [0.0] * (6 - len(r)) for r in rows], float)
    return d, np.zeros(len(d), bool)


def trapezoid(length, v0, v, v1, a):
    """Seconds for ``length`` from v0 up to v (if there is room), down to v1, at ``a``."""
    peak = min(v, math.sqrt((2 * a * length + v0 ** 2 + v1 ** 2) / 2))
    up, down = (peak ** 2 - v0 ** 2) / (2 * a), (peak ** 2 - v1 ** 2) / (2 * a)
    return (peak - v0) / a + (peak - v1) / a + (length - up - down) / peak


@pytest.mark.parametrize("rules", [KLIPPER, RRF, MARLIN], ids=["klipper", "rrf", "marlin"])
def test_one_move_from_rest_to_rest(rules):
    d, stops = moves((100.0, 0.0))
    t = plan(d, np.array([50.0]), stops, machine(rules))
    assert t[0] == pytest.approx(100 / 50 + 50 / 1000, rel=1e-9)


@pytest.mark.parametrize("rules,corner", [
    (KLIPPER, 5.0),                                   # square_corner_velocity, by definition
    (RRF, 15.0),                                      # X's and Y's jerk: each changes by v
    (MARLIN, math.sqrt(1000 * 0.013 * (1 + math.sqrt(2)))),   # a·JD·sin(θ/2)/(1 − sin(θ/2))
], ids=["klipper", "rrf", "marlin"])
def test_a_square_corner_is_taken_at_the_junction_speed_of_the_firmware(rules, corner):
    d, stops = moves((50.0, 0.0), (0.0, 50.0))
    t = plan(d, np.array([40.0, 40.0]), stops, machine(rules))
    assert t.tolist() == pytest.approx([trapezoid(50, 0, 40, corner, 1000),
                                        trapezoid(50, corner, 40, 0, 1000)], rel=1e-9)


def test_klipper_holds_a_junction_to_an_extra_axis_corner_velocity():
    # C turns 1°/mm on the first move and not on the second: its speed changes by v·1 deg/s,
    # at most its instantaneous corner velocity (1 deg/s): the junction at 1 mm/s
    d, stops = moves((50.0, 0.0, 0.0, 0.0, 50.0), (50.0, 0.0))
    t = plan(d, np.array([40.0, 40.0]), stops, machine(KLIPPER, jerk_C=1.0))
    assert t.tolist() == pytest.approx([trapezoid(50, 0, 40, 1, 1000),
                                        trapezoid(50, 1, 40, 0, 1000)], rel=1e-9)


def test_klipper_plans_a_move_without_xyz_from_rest_to_rest_at_its_axis_limits():
    # 30° of C (its length: the largest axis change) at F 100°/s asked, C held to 60°/s and
    # 600°/s²; max_velocity (300) would not hold it, the stop before and after does
    d, stops = moves((10.0, 0.0), (0.0, 0.0, 0.0, 0.0, 30.0), (10.0, 0.0))
    lim = machine(KLIPPER, speed_C=60.0, accel_C=600.0)
    t = plan(d, np.array([40.0, 100.0, 40.0]), stops, lim)
    assert t[1] == pytest.approx(trapezoid(30, 0, 60, 0, 600), rel=1e-9)
    assert t[0] == pytest.approx(trapezoid(10, 0, 40, 0, 1000), rel=1e-9)
    # RepRapFirmware joins it to its neighbours (at its jerk): quicker
    assert plan(d, np.array([40.0, 100.0, 40.0]), stops, machine(RRF, speed_C=60.0, accel_C=600.0)).sum() < t.sum()


def test_klipper_minimum_cruise_ratio_caps_a_short_move_peak():
    # a 2 mm move at 1000 mm/s²: with no cruise ratio it peaks at √(a·L) = 44.7 mm/s; with
    # 0.5 its peak is √(0.5·a·L) = 31.6 mm/s, as klippy's pseudo-acceleration gives
    d, stops = moves((2.0, 0.0))
    free = plan(d, np.array([100.0]), stops, machine(KLIPPER))[0]
    held = plan(d, np.array([100.0]), stops, machine(KLIPPER, mcr=0.5))[0]
    assert free == pytest.approx(2 * math.sqrt(2.0 / 1000), rel=1e-9)
    v = math.sqrt(0.5 * 1000 * 2.0)
    assert held == pytest.approx(2 * v / 1000 + (2.0 - v * v / 1000) / v, rel=1e-9)


def test_a_short_look_ahead_cannot_reach_the_speed_a_long_one_does():
    # 100 moves of 0.1 mm straight on: with the whole job ahead the head reaches 31.6 mm/s at
    # 100 mm/s² over the first half; Marlin's 16 blocks hold it to √(2·a·1.6 mm) = 17.9 mm/s
    d, stops = moves(*[(0.1, 0.0)] * 100)
    full = plan(d, np.full(100, 100.0), stops, machine(replace(RRF, lookahead=0), accel=100.0))
    short = plan(d, np.full(100, 100.0), stops, machine(MARLIN, accel=100.0))
    assert full.sum() == pytest.approx(2 * math.sqrt(2 * 5.0 / 100), rel=1e-6)
    assert short.sum() > 1.4 * full.sum()


def test_a_stop_before_a_move_starts_it_from_rest():
    d, _ = moves((50.0, 0.0), (50.0, 0.0))
    stops = np.array([False, True])       # a dwell between: two moves from rest to rest
    t = plan(d, np.array([40.0, 40.0]), stops, machine(KLIPPER))
    assert t.tolist() == pytest.approx([trapezoid(50, 0, 40, 0, 1000)] * 2, rel=1e-9)
