"""The web dashboard's static files (served by c5xd/dashboard/routes.py); a package so installs carry them."""
