"""c5xd: the printer-side daemon, in parts that each own their state (docs/architecture.md).

- ``main``, ``config``   the ``c5xd`` command; the one YAML file, validated at load
- ``bus``, ``storage``    part-to-part events; SQLite (WAL) and one folder of files per job
- ``http/``      the aiohttp server and endpoint registry, auth, origin checks, request bodies,
                 JSON errors, the OpenAPI document, the client event stream, uploads
- ``jobs/``      the job store and its state machine, the queue (print order), slicing workers,
                 the upload check
- ``printer/``   the printer's connection and state, the print run, heaters, console, progress,
                 the G-code modal state and the job file read as it streams
- ``probing/``   calibration routines and the stored offsets
- ``machine/``   the machine model (with calibration) and the bundled machine configs
- ``link/``      the serial line protocol, transport and streamer
- ``sim/``       the firmware simulator on a pseudo-terminal
- ``octoprint/`` the OctoPrint-compatible API for slicers and apps
- ``dashboard/`` the bundled web dashboard's routes
"""

__version__ = "0.1.0"

# the HTTP port when none is configured: clear of Moonraker's 7125 (and the 7126... of KIAUH's
# further instances) and OctoPrint's 5000, which share printer hosts with it
DEFAULT_PORT = 7350
