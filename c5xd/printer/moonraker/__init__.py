"""A Klipper printer through Moonraker: the printer connection of its own kind.

Beside the serial connection (:mod:`c5xd.printer.connection`, :mod:`c5xd.printer.print_run`)
and held to the same interface (:mod:`c5xd.printer.kinds`), one module per concern:

- :mod:`.client`: the transport: Moonraker's websocket (JSON-RPC 2.0, aiohttp), reconnecting
  on its own, and its HTTP upload;
- :mod:`.objects`: Klipper's printer objects as c5xd's printer state (state, position by the
  G-code axis map, heaters by the firmware names c5xd uses);
- :mod:`.connection`: the connection part: Klipper's readiness, the subscription, the console
  (``printer.gcode.script``, replies from ``notify_gcode_response``);
- :mod:`.prints`: one print: upload, start once, follow ``print_stats``, pause, resume, cancel.
"""
