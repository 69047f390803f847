"""The web dashboard's static files (served by c5xd/dashboard.py); a package so installs carry them."""
