"""Clients of c5xd: the `c5x` command line tool and the web dashboard."""
