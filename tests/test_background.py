"""The multistart computed beside the scan and continuation (eqscan.background): the same
file as one stage after the other, errors and cancellation, and the timings and progress
lines of phases that run at the same time."""

import dataclasses
import io
import json
import threading

import h5py

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from _distributed import VARYING_ROOT_ATTRS, assert_same_file
from eqscan.background import Background
from eqscan.io.checkpoint import Cancelled, ChunkStore, run_chunks
from eqscan.io.timings_file import read_timings
from eqscan.progress import Progress
from eqscan.timings import Timings


@pytest.mark.slow          # the tiny study's compilation (shared with tests/test_shards.py)
def test_the_multistart_beside_the_scan_writes_the_file_of_one_stage_after_another(
        tiny_study, tmp_path):
    from eqscan.study import run_study
    config, beside = tiny_study
    assert config.execution.overlap                                   # the default
    apart = run_study(dataclasses.replace(config, execution=dataclasses.replace(
        config.execution, overlap=False)), tmp_path / "apart.h5", quiet=True)
    assert_same_file(beside, apart, VARYING_ROOT_ATTRS | {"config_json", "config_toml"})
    with h5py.File(beside) as a, h5py.File(apart) as b:     # only [execution] overlap differs
        ja, jb = (json.loads(f.attrs["config_json"]) for f in (a, b))
        assert ja.pop("execution") != jb.pop("execution") and ja == jb
    t_beside, t_apart = (_phases(read_timings(p)) for p in (beside, apart))
    # beside: the multistart starts before the scan's refinement has ended; apart: after
    assert t_beside["multistart"][0] < sum(t_beside["scan refinement + stability"])
    assert t_apart["multistart"][0] >= sum(t_apart["scan refinement + stability"])


def _phases(t) -> dict:
    return {name: (float(s), float(w)) for name, s, w in zip(t["phase"], t["start_s"],
                                                              t["wall_s"])}


def test_an_error_beside_the_multistart_stops_it_and_is_the_one_raised(tmp_path, monkeypatch):
    """The scan fails while the multistart computes its chunks beside it: the multistart
    is asked to stop, stops between chunks with those finished saved, and the scan's error
    is the one raised (the multistart's stages stand in for the real ones: the wiring of
    eqscan.study is what is tested)."""
    import tomllib

    import eqscan.study as study
    from eqscan.config.loader import build_config
    from eqscan.config.schema import StudyConfig
    from _distributed import TINY_STUDY
    config = build_config(StudyConfig, tomllib.loads(TINY_STUDY))
    seen = {}

    def chunks_until_stopped(cases, store, *args, stop=None, **kw):
        def compute(i):
            if i == 1:
                seen["chunk 1"] = True
                stop.wait(10.0)     # the scan fails meanwhile
            return {"x": np.array([float(i)])}
        try:
            return run_chunks("multistart0000", 4, compute, store, False, stop=stop)
        finally:
            seen["stopped"] = stop.is_set()
            seen["done"] = [store.done("multistart0000", i) for i in range(4)]

    def failing_scan(*args, **kw):
        while "chunk 1" not in seen:
            threading.Event().wait(0.01)
        raise RuntimeError("the scan failed")
    monkeypatch.setattr(study, "compute_multistart_stage", chunks_until_stopped)
    monkeypatch.setattr(study, "run_scan_stage", failing_scan)
    with pytest.raises(RuntimeError, match="the scan failed"):
        study.run_study(config, tmp_path / "o.h5", quiet=True)
    assert seen["stopped"] and seen["done"] == [True, True, False, False]
    assert not any(t.name == "eqscan-multistart" for t in threading.enumerate())
    assert not (tmp_path / "o.h5").exists()


def test_cancel_stops_between_chunks_and_keeps_the_finished_ones(tmp_path):
    store = ChunkStore(tmp_path / "o.h5.partial")
    first_done, go_on = threading.Event(), threading.Event()

    def compute(i):
        if i == 1:
            first_done.set()
            go_on.wait(10.0)
        return {"x": np.array([float(i)])}

    bg = Background(lambda stop: run_chunks("s", 5, compute, store, resume=False, stop=stop),
                    "test-background")
    first_done.wait(10.0)
    threading.Timer(0.2, go_on.set).start()
    bg.cancel()                                # waits: chunk 1 is finished and saved
    assert [store.done("s", i) for i in range(5)] == [True, True, False, False, False]
    with pytest.raises(Cancelled):
        bg.result()
    again = run_chunks("s", 5, compute, store, resume=True)
    assert [float(c["x"][0]) for c in again] == [0.0, 1.0, 2.0, 3.0, 4.0]


def test_result_reraises_what_the_background_raised():
    def fails(stop):
        raise ValueError("bad start grid")
    with pytest.raises(ValueError, match="bad start grid"):
        Background(fails, "test-background").result()
    assert Background(lambda stop: 42, "test-background").result() == 42


def test_each_threads_compilation_goes_to_its_own_phase():
    """Two phases open at once in two threads: each gets the tracing and compilation of the
    function it calls, the main thread's phase (open meanwhile) none of either."""
    t = Timings()
    ready = threading.Barrier(2)

    def in_phase(name, fn):
        with t.phase(name):
            ready.wait(10.0)
            fn(jnp.arange(5.0)).block_until_ready()

    f = jax.jit(lambda x: jnp.sin(x) * 2.0 + jnp.tanh(x))
    g = jax.jit(lambda x: jnp.cos(x) ** 3 - jnp.exp(-x))
    with t.phase("waiting"):
        threads = [threading.Thread(target=in_phase, args=a) for a in (("f", f), ("g", g))]
        for th in threads:
            th.start()
        for th in threads:
            th.join()
    phases = {p.name: p for p in t.phases}
    assert phases["f"].trace_s > 0 and phases["f"].compile_s > 0
    assert phases["g"].trace_s > 0 and phases["g"].compile_s > 0
    assert phases["waiting"].trace_s == 0 and phases["waiting"].compile_s == 0
    assert t.total_s() == pytest.approx(phases["waiting"].start_s + phases["waiting"].wall_s)
    assert t.total_s() < sum(p.wall_s for p in t.phases)        # overlapping phases


class _FakeTTY(io.StringIO):
    def isatty(self):
        return True


def test_two_progress_lines_at_once_on_a_terminal_are_printed_line_by_line(monkeypatch):
    import weakref

    import eqscan.progress
    monkeypatch.setattr(eqscan.progress, "_LIVE", weakref.WeakSet())   # none left by others
    buf = _FakeTTY()
    scan = Progress(4, "scan", stream=buf, min_interval_s=0.0)
    scan.update()                              # alone: redrawn in place
    assert buf.getvalue().startswith("\r") and not buf.getvalue().endswith("\n")
    multistart = Progress(2, "multistart", stream=buf, min_interval_s=0.0)
    multistart.update()                        # ends the redrawn line, then its own line
    scan.update()
    lines = buf.getvalue().split("\n")
    assert lines[0].startswith("\rscan: 1/4") and lines[1].startswith("multistart: 1/2")
    assert lines[2].startswith("scan: 2/4")
    multistart.close()
    scan.close()
    assert buf.getvalue().endswith("\n") and buf.getvalue().count("\r") == 1
