"""The Console tab in real headless Chromium: each command shown once, the daemon's polling
hidden unless asked for, clear, history; and the bar of issue 15: during a print streaming at
least 5,000 G-code lines/s (each shown with its answer: twice that into the page), with the
console open for 60 s, a script round trip in the page stays within 100 ms (p95). The measurement is benchmarks/bench_console.py's."""
from __future__ import annotations

import pytest

from benchmarks.bench_console import measure_console, open_console, start_print

from .conftest import Daemon
from .test_dashboard import DESKTOP, PHONE, browser, pytestmark, shot  # noqa: F401 (fixtures)


@pytest.fixture(scope="module")
def fast_daemon(tmp_path_factory):
    # moves take no time: the print streams as fast as the link goes
    d = Daemon(tmp_path_factory.mktemp("console") / "state", sim_speed=1e9, autostart=False)
    try:   # a daemon that never connects is still ended: a left-over process outlives the run
        d.wait_connected()
        yield d
    finally:
        d.terminate()


def rows(page) -> list[str]:
    return page.evaluate("c5x.console.list.map(e => (e.dir === 'send' ? '› ' : '‹ ') + e.line)")


def send(page, command: str) -> None:
    page.fill("#console-input", command)
    page.press("#console-input", "Enter")
    page.wait_for_function("c => c5x.console.list.some(e => e.dir === 'send' && e.line === c)", arg=command)


def test_commands_once_polling_hidden_clear_and_history(browser, fast_daemon):
    for viewport, tag in ((DESKTOP, "1280"), (PHONE, "phone")):
        page = open_console(browser, fast_daemon.url) if viewport is DESKTOP else None
        if page is None:
            page = browser.new_context(viewport=viewport).new_page()
            page.goto(fast_daemon.url + "/")
            page.wait_for_function("document.getElementById('events-pill').textContent === 'live'")
            page.click("button[data-tab=console]")
        send(page, "M115")
        page.wait_for_function("c5x.console.list.some(e => e.dir === 'recv' && /FIRMWARE/i.test(e.line))")
        send(page, "M114")
        page.wait_for_timeout(2500)   # the daemon polls M105 and M114 every 2 s meanwhile
        shown = rows(page)
        assert shown.count("› M115") == 1 and shown.count("› M114") == 1, shown
        assert not [r for r in shown if "M105" in r], shown          # its polling is hidden
        assert "› M115" in page.inner_text("#console-log")
        # asked for, the polling shows (tagged, greyed)
        page.check("#con-poll")
        page.wait_for_function("c5x.console.list.some(e => e.source === 'poll' && /M105/.test(e.line))")
        shot(page, f"console-{tag}")
        page.uncheck("#con-poll")
        # history: up walks back through what was sent, down forward again
        page.focus("#console-input")
        page.press("#console-input", "ArrowUp")
        assert page.input_value("#console-input") == "M114"
        page.press("#console-input", "ArrowUp")
        assert page.input_value("#console-input") == "M115"
        page.press("#console-input", "ArrowDown")
        assert page.input_value("#console-input") == "M114"
        page.click("#btn-con-clear")
        page.wait_for_function("c5x.console.list.length === 0")
        assert page.inner_text("#con-count").startswith("0 line")
        page.context.close()


def test_console_open_during_a_fast_print_keeps_the_page_responsive(browser, fast_daemon):
    page = open_console(browser, fast_daemon.url)
    job_id = start_print(fast_daemon, 900_000)
    try:
        page.wait_for_timeout(2000)
        figures = measure_console(page, fast_daemon, 60.0)
        shot(page, "console-printing-1280")
    finally:
        fast_daemon.post(f"/api/jobs/{job_id}/cancel")
    print("console bar:", figures)
    page.context.close()
    # the page stays responsive and bounded at whatever rate this machine streamed
    assert figures["p95_ms"] <= 100, figures
    assert figures["buffered"] <= 1000 and figures["rows_in_page"] < 100, figures
    # The bar's stream: a print of at least 5,000 G-code lines a second (7,490 with the console
    # open on a quiet 2-core machine on 2026-12-15; on one loaded by other work, or slower, the
    # link cannot reach it: 3,790-4,454 on 2026-12-22's machine, with this session's code and
    # the one before it alike), and the test says so rather than call the bar met on a slower
    # stream
    if figures["lines_per_s"] < 5000:
        pytest.skip(f"the print streamed {figures['lines_per_s']} lines/s, under the 5,000 the "
                    f"bar is measured at; at that rate the page held: {figures}")
