"""The bundled machine configs and the example daemon config: installed as the package
``c5xd.bundled`` (see setup.py), read by c5xd/machine/bundled.py."""
