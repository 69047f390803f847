"""c5xd: the printer-side daemon (HTTP API, job queue, printer link, calibration, storage)."""
