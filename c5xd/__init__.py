"""c5xd: the printer-side daemon (HTTP API, job queue, printer link, calibration, storage).

One file per concern, each component registering its own endpoints with the server
(``server.register_endpoint``), which also feeds ``/openapi.json``:

- ``main``       the ``c5xd`` command: flags, config, serve until SIGTERM
- ``config``     the one YAML file, validated at load; errors name the option
- ``server``     the aiohttp application, the components, the endpoint registry, ``/healthz``
- ``storage``    SQLite (WAL) in the state directory: jobs, queue order, settings, history,
                 calibration results; one folder of files per job
- ``jobs``       what a job is, its states, submission, changes, export/import, recovery
- ``queue``      print order, running/paused, starting the next job when the printer is free
- ``slicer``     slicing and submission checks in worker processes, with progress and cancel
- ``printer``    the printer link (or the simulator), status, the current print
- ``offsets``    calibration: runs the probe routines (``calibration``), stores, applies
- ``events``     live notifications over server-sent events and websockets
- ``octoprint``  ``GET /api/version`` and ``POST /api/files/local`` for slicers' upload
- ``auth``, ``uploads``, ``errors``, ``openapi``: who may call, safe uploads, JSON errors, the doc

``link/`` (the serial protocol engine), ``sim/`` (the firmware simulator), ``calibration``
(probe routines and fits), ``dashboard`` and ``sdnotify`` sit beside these.
"""

__version__ = "0.1.0"

# the HTTP port when none is configured: clear of Moonraker's 7125 (and the 7126... of KIAUH's
# further instances) and OctoPrint's 5000, which share printer hosts with it
DEFAULT_PORT = 7350
