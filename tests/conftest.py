"""What every test runs with."""
import sys

# c5xd does not use embreex (it has no aarch64 wheel; slicing/rays.py casts rays with libigl's
# Embree): the tests run as if it were not installed, also on machines where it is
sys.modules["embreex"] = None
