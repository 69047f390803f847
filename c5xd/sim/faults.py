"""What the simulator may do wrong, on purpose, and the seeded dice that decide when.

Ratios are per numbered line received; counts (``*_at``) are the number of commands the firmware
has executed when the fault strikes. A ratio of 0 and ``None`` counts mean a faultless firmware.
"""
from __future__ import annotations

import random
from dataclasses import dataclass, field


@dataclass
class Faults:
    checksum_errors: float = 0.0    # corrupt one byte of a numbered line as it arrives
    line_errors: float = 0.0        # lose a numbered line entirely (next one is out of sequence)
    dropped_oks: float = 0.0        # execute a command but never say ``ok``
    garbage: float = 0.0            # a line of noise bytes before a response
    busy_storm_at: int | None = None    # flood ``busy: processing`` before this command's ok
    busy_storm_lines: int = 300
    busy_storm_seconds: float = 0.0     # ... spread over this long, the command still unanswered
    reset_at: int | None = None     # reboot (``start``, line numbers back to 0) at this command
    hang_at: int | None = None      # stop answering anything from this command on
    vanish_at: int | None = None    # the port disappears at this command ...
    vanish_for: float | None = 1.0  # ... and returns this many seconds later (None: stays away)
    seed: int = 0
    rng: random.Random = field(init=False, repr=False)

    def __post_init__(self):
        for name in ("checksum_errors", "line_errors", "dropped_oks", "garbage"):
            value = getattr(self, name)
            if not 0.0 <= value < 1.0:
                raise ValueError(f"fault ratio {name} must be in [0, 1), got {value}")
        self.rng = random.Random(self.seed)

    def roll(self, ratio: float) -> bool:
        return ratio > 0.0 and self.rng.random() < ratio

    def corrupt(self, line: str) -> str:
        """``line`` with one character replaced by a different printable one."""
        i = self.rng.randrange(len(line))
        choices = [c for c in "0123456789XYZGMEF. " if c != line[i]]
        return line[:i] + self.rng.choice(choices) + line[i + 1:]

    def noise(self) -> str:
        # line noise: symbols only, so it can never read as ``ok``, ``rs`` or ``start``
        return "".join(self.rng.choice("#$%&'<>?@[]^_`{|}~") for _ in range(self.rng.randrange(3, 12)))

    @classmethod
    def from_dict(cls, data: dict | None) -> "Faults":
        data = dict(data or {})
        known = {f for f in cls.__dataclass_fields__ if f != "rng"}
        unknown = set(data) - known
        if unknown:
            raise ValueError(f"unknown simulator fault(s): {', '.join(sorted(unknown))}")
        return cls(**data)
