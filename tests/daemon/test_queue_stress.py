"""Random traffic against the queue while jobs slice and print, on the real daemon over HTTP.

Seeded and bounded: at most STEPS actions in at most SECONDS (``C5XD_STRESS_SEED`` picks another
seed, ``C5XD_STRESS_STEPS`` more steps). Each action is one a user or a client makes: submit (a
queued G-code or conformal job, an OctoPrint upload that is stored), reorder, start by name,
cancel, re-slice (new settings), rename, delete, pause and start the queue. After each the daemon's state is checked:

- the queue's order is dense and unique, and it is the order the user last asked for (the
  model below follows each request's documented effect; jobs leave it only by printing, a
  cancel or a delete);
- no job is in two states (one row each, at most one on the printer, none on the printer and in
  the queue), and none is lost;
- nothing printing is removed or changed: the printer's current job exists, keeps its G-code,
  its settings and its revision, and a delete or a settings change of it is refused;

and at the end the daemon is stopped and started again on the same state directory: every job
is still there, in the same order, with what it had.
"""
from __future__ import annotations

import os
import random
import time


from .conftest import FAST_SETTINGS, conformal_files, gcode_bytes

SEED = int(os.environ.get("C5XD_STRESS_SEED", "23"))
STEPS = int(os.environ.get("C5XD_STRESS_STEPS", "150"))
SECONDS = 40.0
PACE_S = 0.25            # at most this long between two requests: slices and prints end meanwhile
MAX_CONFORMAL = 2        # each slice costs seconds of CPU: a couple keep slicing going throughout
MAX_RESLICES = 3
WAITING, ACTIVE = ("queued", "slicing", "ready"), ("printing", "paused")
FINAL = ("done", "failed", "cancelled")


class Model:
    """What the user has asked for: the queue's order, the jobs that exist, what a printing
    job was when it started."""

    def __init__(self):
        self.order: list[str] = []
        self.alive: set[str] = set()
        self.deleted: set[str] = set()
        self.conformal: set[str] = set()
        self.on_printer: dict[str, tuple] = {}   # id -> (revision, settings) when first seen active

    def leave(self, job_id: str) -> None:
        if job_id in self.order:
            self.order.remove(job_id)


def snapshot(d) -> dict[str, dict]:
    """Every job, with its queue position, from one answer (one pass of the daemon's loop)."""
    resp = d.get("/api/jobs", params={"limit": 1000})
    assert resp.status_code == 200, resp.text
    jobs = resp.json()["jobs"]
    ids = [j["id"] for j in jobs]
    assert len(ids) == len(set(ids)), f"a job listed twice: {ids}"
    return {j["id"]: j for j in jobs}


def check(d, m: Model, step: str) -> dict[str, dict]:
    printer = d.get("/api/c5xd/printer").json()
    jobs = snapshot(d)
    where = f"after {step}"
    # nothing lost, nothing we removed come back
    assert m.alive <= set(jobs), f"{where}: lost {m.alive - set(jobs)}"
    assert not (m.deleted & set(jobs)), f"{where}: removed jobs back: {m.deleted & set(jobs)}"
    queued = sorted((j for j in jobs.values() if j["queue_position"] is not None),
                    key=lambda j: j["queue_position"])
    positions = [j["queue_position"] for j in queued]
    assert positions == list(range(len(queued))), f"{where}: order not dense/unique: {positions}"
    assert all(j["state"] in WAITING for j in queued), f"{where}: a job in the queue and " \
        f"{[j['state'] for j in queued if j['state'] not in WAITING]}"
    order = [j["id"] for j in queued]
    expected = [i for i in m.order if jobs[i]["state"] in WAITING]
    assert order == expected, f"{where}: the queue reads {order}, the user asked for {expected}"
    on_printer = [j for j in jobs.values() if j["state"] in ACTIVE]
    assert len(on_printer) <= 1, f"{where}: two jobs on the printer: {on_printer}"
    for job in on_printer:
        assert "gcode" in job["files"], f"{where}: printing job {job['id']} lost its G-code"
        seen = m.on_printer.setdefault(job["id"], (job["revision"], job["settings"]))
        assert (job["revision"], job["settings"]) == seen, f"{where}: printing job changed"
    current = (printer.get("job") or {}).get("id")
    if current is not None:   # read first: it may have ended since, but it exists
        assert current in jobs, f"{where}: the printer prints job {current}, which is gone"
        assert jobs[current]["state"] in ACTIVE + FINAL, f"{where}: {jobs[current]}"
    m.order = order
    return jobs


def test_random_traffic_keeps_every_invariant(make_daemon):
    rng = random.Random(SEED)
    # prints of a second or few (sim speed 20): steps land on printing jobs and finished ones
    d = make_daemon(**{"simulator.speed": 20})
    d.wait_connected()
    m = Model()
    counts: dict[str, int] = {}
    reslices = 0
    jobs = check(d, m, "start")
    t0 = time.monotonic()
    steps = 0
    while steps < STEPS and time.monotonic() - t0 < SECONDS:
        steps += 1
        ids = list(jobs)
        waiting = [i for i in m.order]
        # a user re-slices a job they have reviewed (a sliced one), not one still slicing
        conformal = [i for i in m.conformal if jobs.get(i, {}).get("state") in ("ready",) + FINAL]

        def pick(candidates):
            """Mostly G-code jobs: a conformal one cancelled or removed is seconds of slicing
            gone, and slices must end during the run for their races to be tried."""
            plain = [i for i in candidates if i not in m.conformal]
            return rng.choice(plain if plain and rng.random() < 0.85 else candidates)
        choices = ["gcode"] * 3 + ["stored"] + ["order"] * 4 + ["start"] * 2 + ["cancel"] * 2 \
            + ["delete"] * 2 + ["rename"] + ["pause", "resume"]
        if sum(jobs[i]["state"] in WAITING for i in m.conformal & set(jobs)) < MAX_CONFORMAL:
            choices += ["conformal"] * 2
        if conformal and reslices < MAX_RESLICES:
            choices += ["reslice"] * 2
        action = rng.choice(choices)
        if action in ("order", "start", "cancel", "delete", "rename") and not ids:
            action = "gcode"
        if action == "order" and not waiting:
            action = "gcode"
        counts[action] = counts.get(action, 0) + 1
        if action == "gcode":
            resp = d.post("/api/jobs", files={"gcode": (f"g{steps}.gcode",
                                                        gcode_bytes(rng.randint(10, 120)))})
            assert resp.status_code == 201, resp.text
            m.order.append(resp.json()["id"])
            m.alive.add(resp.json()["id"])
        elif action == "stored":
            resp = d.post("/api/files/local", files={"file": (f"s{steps}.gcode", gcode_bytes(20))})
            assert resp.status_code == 201, resp.text
            m.alive.add(resp.json()["job"]["id"])
        elif action == "conformal":
            resp = d.post("/api/jobs", files=conformal_files(settings=FAST_SETTINGS))
            assert resp.status_code == 201, resp.text
            m.order.append(resp.json()["id"])
            m.alive.add(resp.json()["id"])
            m.conformal.add(resp.json()["id"])
        elif action == "order":
            asked = rng.sample(waiting, rng.randint(1, len(waiting)))
            resp = d.request("PUT", "/api/queue/order", json={"jobs": asked})
            if resp.status_code == 200:
                m.order = asked + [i for i in m.order if i not in asked]
                assert [j["id"] for j in resp.json()["jobs"]] == \
                    [i for i in m.order if i in {j["id"] for j in resp.json()["jobs"]}]
            else:   # one of them started printing meanwhile
                assert resp.status_code == 409, resp.text
        elif action == "start":
            target = rng.choice(ids)
            resp = d.post(f"/api/jobs/{target}/start")
            if resp.status_code == 200:
                m.leave(target)
                if resp.json()["state"] in WAITING:       # next: first in the queue
                    m.order.insert(0, target)
            else:
                assert resp.status_code == 409, resp.text
        elif action == "cancel":
            target = pick(ids)
            resp = d.post(f"/api/jobs/{target}/cancel")
            # 202: it was printing (or probing), and the cancel takes effect once the moves
            # already planned have run out; 200: it was waiting, cancelled there and then
            assert resp.status_code in (200, 202, 409), resp.text
            if resp.status_code == 202:
                assert resp.json()["state"] in ACTIVE, resp.text
            if resp.status_code in (200, 202):
                m.leave(target)
        elif action == "delete":
            target = pick(ids)
            resp = d.request("DELETE", f"/api/jobs/{target}")
            if resp.status_code == 200:
                m.leave(target)
                m.alive.discard(target)
                m.conformal.discard(target)
                m.deleted.add(target)
            else:   # refused only while it prints
                assert resp.status_code == 409, resp.text
                assert d.get(f"/api/jobs/{target}").json()["state"] in ACTIVE + FINAL
        elif action == "rename":
            target = rng.choice(ids)
            resp = d.request("PATCH", f"/api/jobs/{target}", json={"name": f"renamed-{steps}"})
            assert resp.status_code == 200, resp.text
        elif action in ("pause", "resume"):     # the queue held a while: jobs wait in it
            resp = d.post("/api/queue/" + ("pause" if action == "pause" else "start"))
            assert resp.status_code == 200, resp.text
        elif action == "reslice":
            target = rng.choice(conformal)
            width = rng.choice([1.0, 1.1, 1.2])
            resp = d.request("PATCH", f"/api/jobs/{target}", json={"settings": {"width": width}})
            if resp.status_code == 200:
                reslices += 1
                if target not in m.order:    # a finished job goes back in the queue, last
                    m.order.append(target)
            else:   # refused only while it prints
                assert resp.status_code == 409, resp.text
        jobs = check(d, m, f"step {steps} ({action})")
        time.sleep(rng.uniform(0, PACE_S))
    elapsed = time.monotonic() - t0
    print(f"\nstress: seed {SEED}, {steps} steps in {elapsed:.1f} s, {counts}, "
          f"{reslices} re-slices, states "
          f"{sorted((s, sum(j['state'] == s for j in jobs.values())) for s in {j['state'] for j in jobs.values()})}")
    assert steps >= 20, f"only {steps} steps in {SECONDS} s: the daemon answers too slowly"

    # nothing lost across a restart: the same jobs, in the same order, with what they had
    d.post("/api/queue/pause")
    before = check(d, m, "the last step")
    d.stop()
    again = make_daemon(**{"simulator.speed": 20})
    after = snapshot(again)
    assert set(after) == set(before)
    def order(jobs):
        return sorted((i for i in jobs if jobs[i]["queue_position"] is not None),
                      key=lambda i: jobs[i]["queue_position"])
    assert order(after) == order(before) == m.order
    # a stop puts slicing back to queued (it slices again) and fails a print it cut short (one
    # that ended between the last look and the stop is done)
    allowed = {"slicing": WAITING, "queued": WAITING, "printing": ("failed", "done"),
               "paused": ("failed",), "ready": ("ready",)}
    for job_id, job in before.items():
        now = after[job_id]
        assert now["state"] in allowed.get(job["state"], (job["state"],)), (job, now)
        for key in ("name", "kind", "settings", "revision", "sources", "created"):
            assert now[key] == job[key], (key, job, now)
        if job["state"] in ("ready", "done") or job["kind"] == "gcode":
            assert "gcode" in now["files"], now
