"""RepRapFirmware 3.5+ (Duet): the reference firmware. Rotary axes (M584 ... R1) follow the NIST
rule for F, so F covers X/Y/Z only; G93 inverse-time feed is supported; M73 sets progress."""
from kinematics.flavours import Flavour

FLAVOUR = Flavour(name="rrf", title="RepRapFirmware", feed_model="xyz", inverse_time=True,
                  planner_moves=64)     # the move ring: 40 (Duet 2) to 60 (Duet 3)
