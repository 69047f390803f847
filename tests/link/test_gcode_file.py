"""A job read from disk as it streams gives the link exactly the commands the whole file, read
and cleaned line by line, would: same order, same text, same file line numbers."""
from __future__ import annotations

from c5xd.printer.gcode_file import BLOCK, GcodeFile
from c5xd.link.protocol import clean_line
from tests.waiting import wait_until


def test_same_commands_as_the_whole_file(tmp_path):
    head = (b"; head\r\nG28 ; home\r\n\r\nN7 G1 X1*44\r\n(c) G1 X2\r\nT0\r\n   \r\n;;\r\n"
            b"M117 caf\xc3\xa9\r\nn9 m105\r\nG1 (mid) X3\r\n")
    body = b"".join(b"G1 X%d Y%d E0.1 ; move\n" % (i, i % 7) if i % 5 else b"; layer\n"
                    for i in range(3 * BLOCK + 17))
    path = tmp_path / "job.gcode"
    path.write_bytes(head + body + b"M84")            # no newline at the end
    text = (head + body + b"M84").decode()
    lines = text.splitlines()
    want = [c for c in (clean_line(l) for l in lines) if c]
    want_lines = [n for n, l in enumerate(lines, 1) if clean_line(l)]
    g = GcodeFile.scan(path)
    assert len(g) == len(want)
    assert [c for _, c in g] == want and [i for i, _ in g] == list(range(len(want)))
    assert [g.file_line(i) for i in range(len(g))] == want_lines
    # the streamer's pattern: forward, and a few behind the newest
    assert g[BLOCK + 3] == (BLOCK + 3, want[BLOCK + 3]) and g[BLOCK - 2][1] == want[BLOCK - 2]
    assert g[-1] == (len(want) - 1, "M84")
    g.close()


def test_the_next_block_is_read_ahead_off_the_streams_thread(tmp_path):
    """The stream reads forward; the block after the one it is in is read in another thread
    meanwhile, so the link thread never stops to read 2,048 lines; close ends that thread."""
    import threading

    path = tmp_path / "job.gcode"
    path.write_bytes(b"".join(b"G1 X%d F600\n" % i for i in range(3 * BLOCK + 5)))
    readers = []

    class Watched(GcodeFile):
        def _read(self, block):
            readers.append((block, threading.current_thread() is threading.main_thread()))
            return super()._read(block)

    g = GcodeFile.scan(path)
    w = Watched(g.path, g._offsets, g._first_lines, len(g))
    assert [c for _, c in w] == [f"G1 X{i} F600" for i in range(3 * BLOCK + 5)]
    assert readers[0] == (0, True)                   # the first block: nothing read ahead yet
    assert sorted(b for b, here in readers[1:] if not here) == [1, 2, 3], readers
    w.close()
    wait_until(lambda: not any(t.name.startswith("c5xd-gcode-ahead") for t in threading.enumerate()),
               "the read-ahead thread to end with close()", 5, interval=0.01)


def test_reads_on_with_every_descriptor_in_use(tmp_path):
    """The file is opened once, at the scan: a print whose daemon has no descriptor left (a
    flood of connections) still reads every block, where opening the file per block failed
    with "[Errno 24] Too many open files" at the next one."""
    import errno
    import os
    import resource

    path = tmp_path / "job.gcode"
    path.write_bytes(b"".join(b"G1 X%d F600\n" % i for i in range(4 * BLOCK + 5)))
    g = GcodeFile.scan(path)
    soft, hard = resource.getrlimit(resource.RLIMIT_NOFILE)
    held = []
    resource.setrlimit(resource.RLIMIT_NOFILE, (min(soft, 4096), hard))
    try:
        while True:
            try:
                held.append(os.open(os.devnull, os.O_RDONLY))
            except OSError as exc:
                assert exc.errno == errno.EMFILE
                break
        commands = [c for _, c in g]
    finally:
        for fd in held:
            os.close(fd)
        resource.setrlimit(resource.RLIMIT_NOFILE, (soft, hard))
        g.close()
    assert commands == [f"G1 X{i} F600" for i in range(4 * BLOCK + 5)]
