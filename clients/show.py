"""Text for people: progress bars, durations, one-line job summaries (the client's output)."""
from __future__ import annotations

# Exit statuses of `c5x watch` (and `submit --watch`): the job's outcome.
OUTCOME_STATUS = {"done": 0, "failed": 1, "cancelled": 4}
FINAL = tuple(OUTCOME_STATUS)


def duration(seconds: float | None) -> str:
    if seconds is None:
        return "?"
    s = int(round(max(0.0, seconds)))
    h, rest = divmod(s, 3600)
    return f"{h}:{rest // 60:02d}:{rest % 60:02d}" if h else f"{rest // 60}:{rest % 60:02d}"


def bar(fraction: float | None, width: int = 30) -> str:
    f = min(1.0, max(0.0, fraction or 0.0))
    filled = int(round(f * width))
    return "[" + "#" * filled + "." * (width - filled) + f"] {f * 100:5.1f}%"


def job_line(job: dict) -> str:
    """``ID  STATE  NAME  (detail)`` for lists."""
    detail = ""
    progress = job.get("progress") or {}
    if job["state"] == "slicing":
        detail = f"slicing {(progress.get('slicing') or 0) * 100:.0f}%"
    elif job["state"] in ("printing", "paused") and progress.get("total_lines"):
        detail = f"line {progress.get('line') or 0}/{progress['total_lines']}"
    elif job.get("reason"):
        detail = job["reason"]
    name = job.get("name") or ""
    return f"{job['id']}  {job['state']:<9}  {name}" + (f"  ({detail})" if detail else "")
