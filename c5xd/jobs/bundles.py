"""A job exported as one file and read back: a zip of its inputs and a manifest (``c5xd-job/1``).

What is read back is only the members the manifest names, each unpacked under a fixed name and
a size limit (a zip bomb says it is small), so an import is an ordinary submission.
"""
from __future__ import annotations

import io
import json
import zipfile
import zlib
from pathlib import Path

from c5xd.http.bodies import parse_json
from c5xd.http.errors import ApiError, bad_request
from c5xd.http.uploads import Part
from c5xd.jobs.files import FILES, mesh_file

EXPORT_FORMAT = "c5xd-job/1"


def pack(job: dict, d: Path) -> bytes:
    """A job as a zip: its inputs (not its G-code when it is sliced here) and a manifest."""
    inputs = {"gcode": d / FILES["gcode"]} if job["kind"] == "gcode" else {
        "mesh": mesh_file(d), "boundary": d / FILES["boundary"]}
    if job["kind"] == "conformal" and (d / FILES["base"]).exists():  # a whole-part job
        inputs["base"] = d / FILES["base"]
    manifest = {"format": EXPORT_FORMAT, "name": job["name"], "kind": job["kind"],
                "settings": job["settings"], "sources": job.get("sources") or {},
                "files": {k: p.name for k, p in inputs.items()},
                "exported_from": job["id"], "report": job.get("report"),
                "calibration": job.get("calibration")}
    buf = io.BytesIO()
    with zipfile.ZipFile(buf, "w", zipfile.ZIP_DEFLATED) as zf:
        zf.writestr("job.json", json.dumps(manifest, indent=1))
        for path in inputs.values():
            zf.write(path, path.name)
    return buf.getvalue()


def unpack(path: Path, staged: Path, limit: int) -> dict[str, Part]:
    """Read an exported job back into submission parts (only its named members, no paths)."""
    try:
        zf = zipfile.ZipFile(path)
    except (zipfile.BadZipFile, OSError, ValueError):
        raise bad_request("part 'bundle' is not a job export (not a zip file)", "invalid_bundle") from None
    with zf:
        try:
            manifest = parse_json(_member(zf, "job.json", staged / "job.json", 1024 * 1024).read_bytes(),
                                  "the export's job.json")
        except ApiError as exc:
            raise bad_request(exc.message, "invalid_bundle") from None
        if not isinstance(manifest, dict) or manifest.get("format") != EXPORT_FORMAT:
            raise bad_request(f"part 'bundle' is not a {EXPORT_FORMAT} export", "invalid_bundle")
        sources, files = manifest.get("sources") or {}, manifest.get("files") or {}
        if not isinstance(sources, dict) or not isinstance(files, dict):
            raise bad_request("job.json: 'sources' and 'files' must be objects", "invalid_bundle")
        parts: dict[str, Part] = {}
        for key, member in files.items():
            if key not in ("mesh", "boundary", "gcode", "base") or not isinstance(member, str):
                raise bad_request(f"job.json names an unknown file {key!r}", "invalid_bundle")
            target = _member(zf, member, staged / f"part-{key}", limit, f"its {key} file")
            source = sources.get(key)
            parts[key] = Part(key, source if isinstance(source, str) else f"{key}{Path(member).suffix}",
                              path=target, size=target.stat().st_size)
        (staged / "job.json").unlink(missing_ok=True)
        if manifest.get("kind") == "conformal":
            parts["settings"] = Part("settings", None, data=json.dumps(manifest.get("settings") or {}).encode())
        if manifest.get("name"):
            parts["name"] = Part("name", None, data=str(manifest["name"]).encode())
    return parts


def _member(zf: zipfile.ZipFile, member: str, target: Path, limit: int, what: str = "job.json") -> Path:
    """Unpack one member to ``target``, streamed, refused once it passes ``limit`` (a zip bomb
    says it is small), and any damage in the archive a 400."""
    try:
        with zf.open(member) as src, open(target, "wb") as out:
            size = 0
            while chunk := src.read(256 * 1024):
                size += len(chunk)
                if size > limit:
                    raise ApiError(413, "too_large", f"the export's {what} unpacks to more than "
                                                     f"{limit / 1e6:.1f} MB")
                out.write(chunk)
    except KeyError:
        raise bad_request(f"the export lacks {what} {member!r}", "invalid_bundle") from None
    except (zipfile.BadZipFile, zlib.error, EOFError, NotImplementedError, RuntimeError, ValueError) as exc:
        raise bad_request(f"the export's {what} {member!r} cannot be unpacked ({exc})",
                          "invalid_bundle") from None
    return target
