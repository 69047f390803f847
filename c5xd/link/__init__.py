"""The printer link: G-code to a printer over serial or TCP, exactly once, several lines in flight.

Interface (what the daemon calls)::

    from c5xd.link import PrinterLink, LinkError, StreamResult, PauseGeometry
    link = PrinterLink(port, baud=250000, *, in_flight=4, timeout=10.0, on_line=None,
                       on_event=None, pause_geometry=PauseGeometry(...), long_timeout=900.0,
                       history=512, reconnect_interval=0.5, reconnect=True)
    await link.connect(); await link.close()
    result = await link.stream(lines, on_progress=lambda acked_line_index, total: ...)
    await link.pause(); await link.resume(); await link.cancel(end_script_lines=None)
    await link.emergency_stop()
    await link.command("M105")  -> list[str]    # response lines, the ``ok`` line last
    link.status -> dict   # connected, state, temperatures, position, line numbers, job progress
    await link.wait_connected(timeout)          # after a vanished port

``port`` is a serial device path or ``socket://host:port``. ``stream`` returns a
:class:`StreamResult` (state done / cancelled / failed, reason, last acknowledged input line,
resends, seconds). ``on_line(direction, text)`` sees every line sent ("send") and received
("recv"); ``on_event(name, data)`` gets connected, disconnected, reconnected, job_started,
job_finished, paused, resumed, pause_requested, action, action_failed, printer_reset,
emergency_stop.
States: disconnected, idle, printing, pausing, paused, resuming, cancelling, halted.

Modules: :mod:`protocol` (pure framing and parsing), :mod:`transport` (opening ports),
:mod:`streamer` (flow control), :mod:`gcode_state` (modal state), :mod:`pause` (pause/resume
moves), :mod:`link` (job policy and reconnection).
"""
from c5xd.link.link import PrinterLink
from c5xd.link.pause import PauseGeometry
from c5xd.link.results import LinkError, StreamResult

__all__ = ["PrinterLink", "PauseGeometry", "LinkError", "StreamResult"]
