"""c5xd: the printer-side daemon (HTTP API, job queue, printer link, calibration, storage)."""

__version__ = "0.1.0"
