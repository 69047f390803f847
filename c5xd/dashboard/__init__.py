"""The bundled web dashboard's routes."""
