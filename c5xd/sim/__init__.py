"""A simulated 5-axis printer firmware (RepRapFirmware or Marlin dialect) on a real pty.

    from c5xd.sim import start_simulator
    sim = await start_simulator(dialect="rrf", sim_speed=float("inf"), truth=MachineTruth(...),
                                faults={"checksum_errors": 0.02}, machine=MachineLimits(...),
                                baud=None, rx_lines=32, axes="XYZAB", tools=(0, 1))
    sim.port          # path of the serial port to open (a stable symlink to the pty)
    sim.log           # executed commands, in order, with the tool pose before/after each
    sim.vanish(1.0); sim.restore(); sim.reset(); sim.host_action("pause")
    sim.firmware        # its state: pos, heaters, halted, executed, last_n
    await sim.close()

``sim_speed`` divides motion, dwell and heating time (``inf``: instantaneous). ``truth`` is the
machine's real geometry, which probing answers from (:mod:`c5xd.sim.geometry`); ``faults`` what
goes wrong on purpose (:mod:`c5xd.sim.faults`); ``baud`` throttles the wire to that rate;
``axes`` the machine's letters (X Y Z, then its tilt and rotation axes: ``XYZUV``,
``XYZBC``, ``XYZ``), ``tools`` the numbers of its heated tools (each a heater ``T<n>``, with the
bed ``B``: M104 T, M109 T, RRF's M568 P S R A and G10 P S R, M140/M190, M116);
``rx_lines`` is the board's receive buffer (lines arriving when it is full are lost, as on a
real UART ring buffer).
"""
from c5xd.sim.faults import Faults
from c5xd.sim.firmware import LogEntry, MachineLimits
from c5xd.sim.geometry import Cylinder, Dome, MachineTruth
from c5xd.sim.server import Simulator, start_simulator

__all__ = ["Faults", "LogEntry", "MachineLimits", "Cylinder", "Dome", "MachineTruth", "Simulator",
           "start_simulator"]
