"""Progress lines: format, throttling, final line, quiet mode, callback use."""

import io

import pytest

from eqscan.progress import Progress, format_duration, format_rate, singular


class FakeClock:
    def __init__(self):
        self.t = 0.0

    def __call__(self):
        return self.t


def test_line_format_rate_and_eta():
    clock, buf = FakeClock(), io.StringIO()
    prog = Progress(40, "scan", stream=buf, clock=clock)
    for _ in range(12):
        clock.t += 1 / 3.1
        prog.update()
    assert prog.line() == "scan: 12/40 chunks  3.1 chunk/s  ETA 9 s"


def test_output_is_throttled_and_last_line_always_printed():
    clock, buf = FakeClock(), io.StringIO()
    with Progress(100, "newton", stream=buf, clock=clock, unit="starts") as prog:
        for _ in range(100):
            clock.t += 0.01        # 100 updates per second
            prog.update()
    lines = buf.getvalue().splitlines()
    assert len(lines) <= 1 + 4 * 1.0 + 1   # at most ~4 lines per second of run time
    assert lines[-1] == "newton: 100/100 starts  100.0 start/s  done in 1 s"
    assert len(set(lines)) == len(lines)   # the last line is not printed twice


def test_close_prints_final_state_after_interruption():
    clock, buf = FakeClock(), io.StringIO()
    with Progress(10, "scan", stream=buf, clock=clock) as prog:
        clock.t += 1.0
        prog.update()       # printed (first)
        clock.t += 0.1
        prog.update()       # throttled
    assert buf.getvalue().splitlines()[-1].startswith("scan: 2/10 chunks")


def test_quiet_prints_nothing():
    clock, buf = FakeClock(), io.StringIO()
    with Progress(5, "scan", stream=buf, clock=clock, quiet=True) as prog:
        for _ in range(5):
            clock.t += 1
            prog.update()
        prog.as_callback()(5, 5)
    assert buf.getvalue() == ""


def test_callback_sets_position_and_total():
    clock, buf = FakeClock(), io.StringIO()
    prog = Progress(0, "grid", stream=buf, clock=clock, unit="cells")
    cb = prog.as_callback()
    clock.t = 2.0
    cb(50, 200)
    assert prog.line() == "grid: 50/200 cells  25.0 cell/s  ETA 6 s"


def test_resumed_items_do_not_count_towards_rate():
    clock, buf = FakeClock(), io.StringIO()
    prog = Progress(10, "scan", stream=buf, clock=clock, min_interval_s=0)
    prog.resumed(6)
    clock.t = 4.0
    prog.update(2)
    assert prog.line() == "scan: 8/10 chunks  2.0 s/chunk  ETA 4 s"


def test_duration_and_rate_formats():
    assert [format_duration(s) for s in (0.4, 59, 200, 7500)] == [
        "0 s", "59 s", "3 min 20 s", "2 h 05 min"]
    assert format_rate(3.14, "chunks") == "3.1 chunk/s"
    assert format_rate(0.05, "chunks") == "20.0 s/chunk"


class FakeTTY(io.StringIO):
    def isatty(self):
        return True


def test_terminal_redraws_one_line_and_ends_it_once():
    clock, buf = FakeClock(), FakeTTY()
    with Progress(3, "continuation", stream=buf, clock=clock, unit="branches",
                  min_interval_s=0.0) as prog:
        for _ in range(3):
            clock.t += 2.0
            prog.update()
    out = buf.getvalue()
    assert out.count("\n") == 1 and out.endswith("\n")
    assert out.count("\r") == 3                 # every update redrew the same line
    assert out.split("\r")[-1].startswith("continuation: 3/3 branches  2.0 s/branch  done")


def test_interrupted_terminal_line_is_ended_by_close():
    clock, buf = FakeClock(), FakeTTY()
    with Progress(10, "scan", stream=buf, clock=clock, min_interval_s=0.0) as prog:
        clock.t += 1.0
        prog.update(4)
    assert buf.getvalue().endswith("\x1b[K\n") and buf.getvalue().count("\n") == 1


def test_plurals_of_units():
    assert [singular(u) for u in ("branches", "chunks", "starts", "blocks", "s", "boxes")] == \
        ["branch", "chunk", "start", "block", "s", "box"]
    assert format_rate(0.5, "branches") == "2.0 s/branch"


def test_notebook_uses_tqdm_auto(monkeypatch):
    tqdm_auto = pytest.importorskip("tqdm.auto")
    import eqscan.progress as progress_mod
    monkeypatch.setattr(progress_mod, "in_notebook", lambda: True)
    created = []

    class Bar(tqdm_auto.tqdm):
        def __init__(self, *a, **k):
            super().__init__(*a, file=io.StringIO(), **k)
            created.append(self)
    monkeypatch.setattr(tqdm_auto, "tqdm", Bar)
    buf = io.StringIO()
    with Progress(5, "multistart", stream=buf, unit="chunks") as prog:
        prog.update(2)
        prog.update(3)
    assert buf.getvalue() == ""                 # the bar, not lines, shows the progress
    assert len(created) == 1 and created[0].n == 5 and created[0].unit == "chunk"


def test_not_a_notebook_outside_a_kernel():
    from eqscan.progress import in_notebook
    assert in_notebook() is False
