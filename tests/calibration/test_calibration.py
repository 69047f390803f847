"""Probe calibration against the simulator, whose true geometry hides offsets of a few tenths."""
import asyncio

import numpy as np
import pytest

from c5xd.probing.calibration import CalibrationError, fit_a_axis, fit_circle, run_a_axis, run_platter_centre, run_tool_z_offset
from c5xd.link import PrinterLink
from c5xd.sim import Cylinder, MachineLimits, MachineTruth, start_simulator

NOMINAL = dict(c_A=(0.0, 0.0, 30.0), c_B=(0.0, 0.0, 35.0))


def hidden_truth(seed: int) -> MachineTruth:
    rng = np.random.default_rng(seed)
    d = rng.uniform(0.15, 0.4, 6) * rng.choice([-1, 1], 6)      # a few tenths, either way
    return MachineTruth(c_a=(0.0, d[0], 30.0 + d[1]), c_b=(d[2], d[3], 35.0 + d[4]),
                        block=Cylinder(12.0 + d[5], -d[5], 4.0, 8.0),
                        tool_z_error={1: float(d[1] * 0.7)}, probe_noise=0.002)


async def _calibrate(truth, dialect, seed=0):
    sim = await start_simulator(dialect, truth=truth, faults=dict(seed=seed))
    link = PrinterLink(sim.port)
    await link.connect()
    try:
        a = await run_a_axis(link, **NOMINAL)
        b = await run_platter_centre(link, c_B=NOMINAL["c_B"])
        t = await run_tool_z_offset(link, tool=1, c_B=NOMINAL["c_B"])
    finally:
        await link.close()
        await sim.close()
    return a, b, t


@pytest.mark.parametrize("seed,dialect", [(1, "rrf"), (2, "marlin"), (3, "rrf")])
def test_hidden_offsets_are_recovered_to_two_hundredths(seed, dialect):
    truth = hidden_truth(seed)
    a, b, t = asyncio.run(_calibrate(truth, dialect, seed))
    assert a.offsets["c_A"][1:] == pytest.approx(truth.c_a[1:], abs=0.02)
    assert a.offsets["c_B"][2] == pytest.approx(truth.c_b[2], abs=0.02)
    assert b.offsets["c_B"][:2] == pytest.approx(truth.c_b[:2], abs=0.02)
    assert t.offsets["tool_offsets"]["T1"][2] == pytest.approx(truth.tool_z_error[1], abs=0.02)
    # the nominal numbers were off by more than the tolerance: something was really measured
    assert abs(truth.c_a[1] - NOMINAL["c_A"][1]) > 0.1 and abs(truth.c_b[0]) > 0.1
    for r in (a, b, t):
        assert r.rms < 0.01 and len(r.residuals) >= 3


def test_the_default_tilts_calibrate_a_platter_high_above_its_axis():
    """The E3D cradle: platter 12 mm above the tilt axis, 45 mm across. At the default ±60° its
    centre swings 10 mm sideways; probes aimed where it lies flat would miss its edge."""
    nominal = dict(c_A=(150.0, 100.0, 40.0), c_B=(150.0, 100.0, 52.0))
    truth = MachineTruth(c_a=(150.0, 100.3, 39.8), c_b=(150.2, 100.3, 52.25), platter_radius=22.5,
                         block=Cylinder(12.0, 0.0, 4.0, 8.0), probe_noise=0.002)

    async def main():
        sim = await start_simulator("rrf", truth=truth)
        link = PrinterLink(sim.port)
        await link.connect()
        try:
            return await run_a_axis(link, **nominal)
        finally:
            await link.close()
            await sim.close()
    a = asyncio.run(main())
    assert min(a.details["tilts"]) <= -60 and max(a.details["tilts"]) >= 60
    assert a.offsets["c_A"][1:] == pytest.approx(truth.c_a[1:], abs=0.02)
    assert a.offsets["c_B"][2] == pytest.approx(truth.c_b[2], abs=0.02)
    assert a.rms < 0.01


def test_a_leaning_tilt_axis_is_measured_as_a_line():
    """A cradle whose axis leans 0.25° off machine X: the routine measures its direction (u_A)
    too, and the kinematics fed with it put a platter point where the true machine has it."""
    lean = np.array([1.0, 0.0035, -0.0025])
    truth = MachineTruth(c_a=(150.0, 100.3, 39.8), u_a=tuple(lean / np.linalg.norm(lean)),
                         c_b=(150.0, 100.3, 52.25), platter_radius=22.5, block=Cylinder(12.0, 0.0, 4.0, 8.0),
                         probe_noise=0.002)

    async def main():
        sim = await start_simulator("rrf", truth=truth)
        link = PrinterLink(sim.port)
        await link.connect()
        try:
            return await run_a_axis(link, c_A=(150.0, 100.0, 40.0), c_B=(150.0, 100.0, 52.0))
        finally:
            await link.close()
            await sim.close()
    a = asyncio.run(main())
    u = np.asarray(a.offsets["u_A"])
    assert np.degrees(np.arccos(np.clip(u @ truth.u_a, -1, 1))) < 0.02
    assert a.details["direction_off_nominal_deg"] == pytest.approx(0.246, abs=0.02)
    # the measured line is the true one: at the platter centre's X and 20 mm to either side
    ca = np.asarray(a.offsets["c_A"])
    for dx in (-20.0, 0.0, 20.0):
        on_fit = ca + dx / u[0] * u
        on_true = np.asarray(truth.c_a) + (on_fit[0] - truth.c_a[0]) / truth.u_a[0] * np.asarray(truth.u_a)
        assert np.linalg.norm(on_fit - on_true) < 0.02
    assert a.offsets["c_B"][2] == pytest.approx(truth.c_b[2], abs=0.02)
    # the result is what kinematics takes
    from kinematics import load_machine
    from pathlib import Path
    machine = load_machine(str(Path(__file__).resolve().parents[2] / "config" / "e3d-toolchanger.yaml"))
    calibrated = machine.with_calibration(a.offsets)
    assert np.allclose(calibrated.config.geometry.u_A, u)


def test_a_probe_that_does_not_fit_the_model_is_refused():
    truth = hidden_truth(4)
    truth.probe_noise = 0.05           # a dirty platter / a sticky probe

    async def main():
        sim = await start_simulator("rrf", truth=truth)
        link = PrinterLink(sim.port)
        await link.connect()
        try:
            with pytest.raises(CalibrationError, match="residuals too large"):
                await run_a_axis(link, **NOMINAL)
        finally:
            await link.close()
            await sim.close()
    asyncio.run(main())


def test_fits_on_exact_data_and_their_refusals():
    a = np.array([-40.0, 0.0, 25.0, 50.0])
    cy, cz, h = 0.7, 28.0, 6.0
    y = np.array([-3.0, 0.0, 2.0, 4.0])
    z = cz + (h + np.sin(np.radians(a)) * (y - cy)) / np.cos(np.radians(a))
    fy, fz, fh, res = fit_a_axis(y, z, a)
    assert (fy, fz, fh) == pytest.approx((cy, cz, h), abs=1e-9) and np.abs(res).max() < 1e-9
    with pytest.raises(CalibrationError, match="three or more different tilts"):
        fit_a_axis(y[:2], z[:2], a[:2])
    t = np.radians([10.0, 100.0, 200.0])
    x, y0, r, res = fit_circle(np.column_stack([1.5 + 12 * np.cos(t), -0.5 + 12 * np.sin(t)]))
    assert (x, y0, r) == pytest.approx((1.5, -0.5, 12.0)) and np.abs(res).max() < 1e-9
    with pytest.raises(CalibrationError, match="three or more points"):
        fit_circle([[0, 0], [1, 1]])


@pytest.mark.parametrize("lean_deg, toward", [(0.08, 30.0), (0.03, 200.0)])
def test_the_b_axis_direction_is_recovered_to_a_hundredth_of_a_degree(lean_deg, toward):
    """A B axis a few hundredths of a degree off square (the case where slicing near the pole
    used to go wrong), found from the platter top; the reference block is stepped around."""
    from c5xd.probing.calibration import run_b_axis
    t, d = np.radians(lean_deg), np.radians(toward)
    u_b = (np.sin(t) * np.cos(d), np.sin(t) * np.sin(d), np.cos(t))
    truth = MachineTruth(c_a=(150.0, 100.3, 39.8), c_b=(150.2, 100.3, 52.25), u_b=u_b,
                         platter_radius=22.5, block=Cylinder(12.0, 0.0, 4.0, 8.0), probe_noise=0.002)

    async def main():
        sim = await start_simulator("rrf", truth=truth)
        link = PrinterLink(sim.port)
        await link.connect()
        try:
            return await run_b_axis(link, c_B=(150.0, 100.0, 52.0))
        finally:
            await link.close()
            await sim.close()

    result = asyncio.run(main())
    u = np.asarray(result.offsets["u_B"])
    error = np.degrees(np.arccos(np.clip(u @ np.asarray(u_b), -1, 1)))
    assert error < 0.01, (error, result.details)
    assert result.details["direction_off_z_deg"] == pytest.approx(lean_deg, abs=0.01)
    assert result.rms < 0.005 and result.details["probes"] >= 24


def test_a_tilt_axis_about_y_turning_the_other_way_is_measured_in_its_own_frame():
    """The Klipper build: the cradle tilts about machine Y, its motor the other way (sign -1, so
    G-code B = −the right-hand angle about +Y), letters B and C. The fit runs in the axis's own
    frame: the line across it (X) and its height are found; the +X assumption could not fit."""
    nominal = dict(c_A=(175.0, 175.0, 30.0), c_B=(175.0, 175.0, 42.0))
    # the simulator turns by the G-code value: the axis reversed there (Machine.truth does so)
    truth = MachineTruth(c_a=(175.3, 175.0, 29.8), u_a=(0.0, -1.0, 0.0), c_b=(175.3, 175.0, 42.1),
                         platter_radius=30.0, block=Cylinder(12.0, 0.0, 4.0, 8.0), probe_noise=0.002)

    async def main(**frame):
        sim = await start_simulator("marlin", truth=truth, axes="XYZBC",
                                    machine=MachineLimits(x=(0, 350), y=(0, 350), z=(0, 300),
                                                          a=(-100, 100)))
        link = PrinterLink(sim.port, axes="XYZBC")
        await link.connect()
        try:
            return await run_a_axis(link, axes="BC", **nominal, **frame)
        finally:
            await link.close()
            await sim.close()
    a = asyncio.run(main(u_A=(0.0, 1.0, 0.0), signs=(-1, 1)))
    assert a.offsets["c_A"][0] == pytest.approx(truth.c_a[0], abs=0.02)     # across the axis
    assert a.offsets["c_A"][2] == pytest.approx(truth.c_a[2], abs=0.02)
    assert a.offsets["c_B"][2] == pytest.approx(truth.c_b[2], abs=0.02)
    u = np.asarray(a.offsets["u_A"])
    assert np.degrees(np.arccos(np.clip(u @ [0.0, 1.0, 0.0], -1, 1))) < 0.05   # +Y, as configured
    assert a.rms < 0.01
    with pytest.raises(CalibrationError):       # what the routine did before: a tilt about +X
        asyncio.run(main())
