"""The printer link: G-code to a printer over serial or TCP, exactly once, several lines in flight.

Interface (what the daemon calls)::

    from c5xd.link import PrinterLink, LinkError, StreamResult, PauseGeometry
    link = PrinterLink(port, baud=250000, *, in_flight=4, timeout=10.0, on_line=None,
                       on_event=None, pause_geometry=PauseGeometry(...), long_timeout=900.0,
                       history=512, reconnect_interval=0.5, reconnect=True, axes="XYZAB",
                       stall_timeout=120.0)
    await link.connect(); await link.close()
    result = await link.stream(lines, on_progress=lambda acked_line_index, total: ...)
    await link.pause(); await link.resume()
    await link.cancel(end_script_lines=None, before=())   # lines, or position -> lines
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

``axes`` are the machine's letters (linear, then rotary), for the modal state a pause saves.
Line numbers: a firmware that asks for a line never sent (one that kept its counter from an
earlier host) is put back on ours with a numbered ``N<n> M110 N<n>`` while no job line has been
accepted; later, the job fails saying so. ``timeout`` is silence; ``stall_timeout`` is no line
accepted, whatever ``busy:``/``wait`` lines come meanwhile (``long_timeout`` with a long
command out).

Modules: :mod:`protocol` (pure framing and parsing), :mod:`transport` (opening ports; bytes
pushed to the streamer as they come), :mod:`streamer` (flow control), :mod:`c5xd.gcode` (G-code
text, modal state), :mod:`pause` (pause/resume moves), :mod:`link` (job policy and
reconnection), :mod:`thread` (the link's own thread and loop, as the daemon runs it: a
``PrinterLink`` is used from the loop it was made on, and from other threads only through
``LinkThread.call``/``post``).
"""
from c5xd.link.link import PrinterLink
from c5xd.link.pause import PauseGeometry
from c5xd.link.results import LinkError, StreamResult

__all__ = ["PrinterLink", "PauseGeometry", "LinkError", "StreamResult"]
