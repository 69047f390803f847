"""What a streamed job comes to, and the link's one error type."""
from __future__ import annotations

from dataclasses import asdict, dataclass


class LinkError(Exception):
    """The printer link cannot do what was asked (not connected, no job, port unusable, ...)."""


@dataclass
class StreamResult:
    state: str                    # "done" | "cancelled" | "failed"
    reason: str | None            # why it did not finish (None when done)
    lines: int                    # commands in the job (comments and blank lines excluded)
    # Known acknowledged: when a job stops early, up to ``in_flight`` more lines may already sit
    # in the firmware's buffer and run; these figures never count a line that did not.
    acked: int                    # commands the firmware acknowledged
    last_acked_line: int | None   # 0-based index, in the input lines, of the last acknowledged one
    resends: int                  # resend rounds the firmware asked for (bursts counted once)
    seconds: float
    tickles: int = 0              # M105s sent to recover lost acknowledgements
    bytes_sent: int = 0           # on the wire, resends and tickles included

    def as_dict(self) -> dict:
        return asdict(self)
