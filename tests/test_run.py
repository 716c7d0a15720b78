"""The run layer: a study gives the same traces on every executor and however its batches are
split; a worker that dies is retried once, then reported; the CLI writes a manifest."""

from __future__ import annotations

import json
import os
from pathlib import Path

import numpy as np
import pytest

from firmware_model.build import load_spec
from firmware_model.cli.hilkit import main
from firmware_model.run import Study, WorkerLostError, open_executor, simulate
from firmware_model.run.executors import EXECUTOR
from firmware_model.sim import scenario

SPEC = load_spec()


def _assert_same(a: dict, b: dict) -> None:
    assert a.keys() == b.keys()
    for run in a:
        ta, tb = a[run], b[run]
        assert np.array_equal(ta.t, tb.t), run
        assert ta.signals.keys() == tb.signals.keys(), run
        for name in ta.signals:
            assert ta[name].shape == tb[name].shape, (run, name)
            assert np.array_equal(ta[name], tb[name], equal_nan=True), (run, name)
        keep = lambda m: {k: v for k, v in m.items() if k != "wall_s"}  # noqa: E731 -- timing only
        assert keep(ta.meta) == keep(tb.meta), run


def _montecarlo(modes=("float", "fixed"), batch: int = 64) -> Study:
    sc = scenario.load("step")
    return Study(SPEC, ((sc, "rcsmc"), (sc, "pi")), modes, batch).with_spread({"rs": 0.3, "j": 0.2, "b": 0.5}, 7)


@pytest.mark.slow
def test_montecarlo_identical_on_serial_process_and_dask():
    """64 drives drawn from spreads, float and fixed: serial in one piece, a process pool and a
    2-worker Dask LocalCluster (each splits every batch in two) give equal traces."""
    study = _montecarlo()
    with open_executor("serial") as ex:
        serial = simulate(study, ex)
    assert int(serial[("step", "rcsmc", "float")].meta["batch"]) == 64
    assert serial[("step", "pi", "fixed")]["omega"].shape[1] == 64
    # the draw differs between drives: a split in the wrong place could not pass unnoticed
    omega = serial[("step", "rcsmc", "float")]["omega"]
    assert not np.array_equal(omega[:, 0], omega[:, 63])
    assert len(study.jobs(2)) == 8
    with open_executor("process", workers=2) as ex:
        _assert_same(serial, simulate(study, ex, parts=2))
    with open_executor("dask", workers=2) as ex:
        _assert_same(serial, simulate(study, ex, parts=2))


def test_parts_for_workers():
    """Batches are cut only when there are fewer runs than workers."""
    sc = scenario.load("step")
    assert Study(SPEC, ((sc, "pi"),), ("fixed",), 64).parts_for(4) == 4
    assert Study(SPEC, ((sc, "pi"), (sc, "rcsmc")), ("fixed",), 64).parts_for(4) == 2
    assert Study(SPEC, ((sc, "pi"), (sc, "rcsmc")), ("float", "fixed"), 64).parts_for(4) == 1
    assert Study(SPEC, ((sc, "pi"),), ("fixed",), 1).parts_for(4) == 1


@pytest.mark.slow
def test_split_batch_equals_whole():
    """A batch cut into uneven parts, in float and fixed, is the batch run whole."""
    study = _montecarlo(batch=5)
    with open_executor("serial") as ex:
        whole = simulate(study, ex)

    class Split:  # the serial executor, cutting every batch in three
        name, workers = "split", 3

        def map(self, fn, args, labels):
            assert sorted({d["batch"] for d in labels}) == [1, 2]
            return [fn(*a) for a in args]

    _assert_same(whole, simulate(study, Split(), parts=3))


def test_a_reduce_runs_in_the_worker_and_joins_the_parts_in_drive_order():
    """simulate(..., reduce=drive_metrics, signals=DRIVE_METRIC_SIGNALS): the per-drive metrics of
    a batch cut in three parts, computed where each part ran (a process pool) on traces that
    recorded only the metrics' signals, equal the metrics of the whole batch's full trace,
    drive by drive; what the pool sends back is the list, not a trace."""
    from functools import partial

    from firmware_model.analysis.experiments import batch_metrics
    from firmware_model.run.study import DRIVE_METRIC_SIGNALS, drive_metrics

    study = _montecarlo(modes=("fixed",), batch=5)
    with open_executor("serial") as ex:
        whole = simulate(study, ex)
    with open_executor("process", workers=2) as ex:
        per = simulate(study, ex, parts=3, reduce=partial(drive_metrics, {}), signals=DRIVE_METRIC_SIGNALS)
    assert per.keys() == whole.keys()
    for (name, c, mode), tr in whole.items():
        got = per[(name, c, mode)]
        assert isinstance(got, list) and len(got) == 5
        want = batch_metrics(name, tr, study.runs[0][0])
        assert got == want, (name, c)
    # the drives differ, so a part joined out of order could not pass
    assert len({d["overshoot_pct"] for d in per[("step", "rcsmc", "fixed")]}) > 1


def test_process_pool_traces_come_back_through_files_and_leave_none():
    """The pool's results come back through its folder (on /dev/shm where it exists): the traces
    equal serial's, their arrays are writable (private pages of the mapping), no file is left
    after the map and the folder goes with the pool."""
    study = _montecarlo(modes=("fixed",), batch=6)
    with open_executor("serial") as ex:
        serial = simulate(study, ex)
    with open_executor("process", workers=2) as ex:
        folder = Path(ex.folder)
        assert folder.is_dir() and (str(folder).startswith("/dev/shm/") or not os.access("/dev/shm", os.W_OK))
        pooled = simulate(study, ex, parts=2)
        assert list(folder.iterdir()) == []
        one = ex.map(_trace_part, [(study,)], [{"job": "one"}])[0]
        assert list(folder.iterdir()) == []
    assert not folder.exists()
    _assert_same(serial, pooled)
    whole = serial[("step", "rcsmc", "fixed")]
    assert all(np.array_equal(one[n], whole[n], equal_nan=True) for n in whole.signals)
    omega = one["omega"]  # one part, no concat's copy: the mapped pages themselves
    assert not omega.flags.owndata
    omega[0, 0] = 1.5
    assert omega[0, 0] == 1.5


def _trace_part(study: Study):
    from firmware_model.run.study import run_job

    return run_job(study, study.jobs(1)[0])


def test_a_result_the_folder_cannot_take_comes_back_through_the_pipe(tmp_path):
    """A folder that refuses the file (here: gone; a full /dev/shm alike): the result is pickled
    whole, as without a folder, and unpacks to the same arrays."""
    from firmware_model.run.executors import _unpack, _ViaFile

    arrays = {"a": np.arange(10.0), "b": np.arange(6, dtype=np.int64).reshape(2, 3)}
    ok = _ViaFile(dict, str(tmp_path))(arrays)
    assert ok[1] is not None and Path(ok[1]).exists()
    gone = _ViaFile(dict, str(tmp_path / "gone"))(arrays)
    assert gone[1] is None
    for packed in (ok, gone):
        back = _unpack(packed)
        assert back.keys() == arrays.keys() and all(np.array_equal(back[k], arrays[k]) for k in arrays)
        assert back["b"].dtype == np.int64 and back["b"].shape == (2, 3)
    assert not Path(ok[1]).exists()  # unlinked once mapped


def _die_once(marker: str) -> int:
    if not os.path.exists(marker):
        Path(marker).write_text("died")
        os._exit(17)
    return os.getpid()


def _die(_marker: str) -> int:
    os._exit(17)


def test_process_pool_retries_a_killed_worker(tmp_path):
    with open_executor("process", workers=2) as ex:
        pids = ex.map(_die_once, [(str(tmp_path / "marker"),)], [{"job": "one"}])
    assert (tmp_path / "marker").read_text() == "died" and pids[0] != os.getpid()


def test_process_pool_reports_a_worker_that_keeps_dying(tmp_path):
    with open_executor("process", workers=2) as ex, pytest.raises(WorkerLostError) as e:
        ex.map(_die, [("x",)], [{"scenario": "step", "controller": "pi"}])
    assert "scenario=step controller=pi" in str(e.value) and "also on retry" in str(e.value)


@pytest.mark.parametrize(
    "name,why",
    [
        ("thread", "choose serial, process, dask or dask://HOST:PORT"),
        ("dask://host", "expected dask://HOST:PORT"),
        ("dask://host:0", "port 1..65535"),
        ("tcp://:8786", "expected tcp://HOST:PORT"),
        ("dask://h:99999", "port 1..65535"),
    ],
)
def test_executor_names_refused(name, why):
    assert why in EXECUTOR.check(name)
    with pytest.raises(ValueError):
        with open_executor(name):
            pass


def test_executor_names_accepted():
    for name in ("serial", "process", "dask", "dask://10.0.0.1:8786", "tcp://sched:8786"):
        assert EXECUTOR.check(name) is None, name


def test_cli_bad_executor_is_bad_input(tmp_path, capsys):
    with pytest.raises(SystemExit) as e:
        main(["sim", "step", "--executor", "threads", "--out", str(tmp_path / "o")])
    assert e.value.code == 2
    err = capsys.readouterr().err
    assert "--executor" in err and "choose serial, process, dask" in err
    assert not (tmp_path / "o").exists()


def test_cli_manifest(tmp_path, capsys):
    out = tmp_path / "o"
    argv = ["sim", "step", "--controller", "all", "--batch", "3", "--spread", "j=0.2", "--executor", "serial"]
    argv += ["--no-progress", "--out", str(out)]
    assert main(argv) == 0
    m = json.loads((out / "manifest.json").read_text())
    assert m["command"] == ["hilkit", *argv]
    assert m["spec"]["spec_sha256"] == load_spec().__dict__["_params"].spec_hash
    assert len(m["spec"]["build_sha256"]) == 64
    assert m["study"] == {
        "kind": "scenario",
        "modes": ["float"],
        "runs": [["step", "rcsmc"], ["step", "csmc"], ["step", "pi"]],
        "batch": 3,
        "dsp": "model",
        "engine": "compiled",
        "gains": "spec",
        "continuous": False,
    }
    assert m["executor"] == {"name": "serial", "workers": 1}
    assert [j["controller"] for j in m["jobs"]] == ["rcsmc", "csmc", "pi"]
    assert m["wall_s"] > 0 and m["versions"]["hilkit"]
    listed = {Path(p.split(",")[0]).name for p in m["outputs"]}
    assert {"step_rcsmc.npz", "step_pi.csv", "step_batch_metrics.json"} <= listed
    assert all((out / name).exists() for name in listed)


def test_cli_unreachable_scheduler_is_one_line_exit_3(tmp_path, capsys, monkeypatch):
    """A scheduler that does not answer: one line naming --executor and why, exit 3, no folder."""
    from firmware_model.run import executors

    monkeypatch.setattr(executors, "CONNECT_TIMEOUT_S", 1)
    out = tmp_path / "o"
    assert main(["sim", "step", "--executor", "dask://127.0.0.1:9", "--no-progress", "--out", str(out)]) == 3
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and err[0].startswith("hilkit: sim: --executor dask://127.0.0.1:9: cannot reach"), err
    assert not out.exists()
