"""Long lists are paged, never cut silently: /api/jobs and /api/queue take limit and offset and
say the total; a queue of any length can be reordered (the listed jobs go to its head)."""
from __future__ import annotations

import time

from .conftest import gcode_bytes, wait_until


def test_1020_waiting_jobs_page_and_reorder(make_daemon):
    d = make_daemon()
    d.post("/api/queue/pause")
    # the jobs go straight into the store (as 1,020 uploads would): only paging is tested here
    storage = d.server.storage
    now = time.time()
    ids = [f"{k:012x}" for k in range(1020)]

    def insert():
        for k, jid in enumerate(ids):
            storage.job_dir(jid).mkdir(parents=True, exist_ok=True)
            (storage.job_dir(jid) / "job.gcode").write_bytes(gcode_bytes(1))
            storage.insert_job({"id": jid, "name": f"j{k}", "kind": "gcode", "state": "ready",
                                "settings": {}, "sources": {},
                                "created": now + k, "updated": now + k})
            storage.append_to_queue(jid)     # as the queue does with a new job
    d.loop.call_soon_threadsafe(insert)
    q = wait_until(lambda: d.get("/api/queue").json(), "the 1,020 jobs in the queue", 30,
                   interval=0.1, until=lambda q: q.get("total") == 1020)
    assert q["total"] == 1020 and len(q["jobs"]) == 1000 and q["limit"] == 1000
    last = d.get("/api/queue", params={"limit": 50, "offset": 1000}).json()
    assert [j["id"] for j in last["jobs"]] == ids[1000:] and last["total"] == 1020
    jobs = d.get("/api/jobs", params={"limit": 7, "offset": 1015}).json()
    assert [j["id"] for j in jobs["jobs"]] == ids[1015:] and jobs["total"] == 1020
    assert d.get("/api/jobs", params={"state": "done"}).json()["total"] == 0
    for bad in ({"limit": 0}, {"limit": 1001}, {"offset": -1}, {"limit": "x"},
                {"offset": 14338516840334164492288}):  # schemathesis found this one a 500
        r = d.get("/api/jobs", params=bad)
        assert r.status_code == 400 and ("'limit'" in r.text or "'offset'" in r.text), (bad, r.text)

    # the two last jobs, which no first page shows, move to the head
    r = d.request("PUT", "/api/queue/order", json={"jobs": [ids[1019], ids[1018]]})
    assert r.status_code == 200, r.text
    head = d.get("/api/queue", params={"limit": 3}).json()["jobs"]
    assert [j["id"] for j in head] == [ids[1019], ids[1018], ids[0]]
    # every one of them, reversed
    r = d.request("PUT", "/api/queue/order", json={"jobs": ids[::-1]})
    assert r.status_code == 200, r.text
    assert d.get("/api/queue", params={"limit": 1, "offset": 1019}).json()["jobs"][0]["id"] == ids[0]
    assert d.get(f"/api/jobs/{ids[0]}").json()["queue_position"] == 1019


def test_an_offset_past_what_the_database_counts_is_a_400(daemon):
    r = daemon.get("/api/jobs?limit=37&offset=14338516840334164492288")
    assert r.status_code == 400 and "'offset' must be from 0 to" in r.json()["error"]["message"]
    assert daemon.get(f"/api/jobs?offset={2 ** 63 - 1}").json()["jobs"] == []
