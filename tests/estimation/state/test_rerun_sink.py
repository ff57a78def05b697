import numpy as np
import pytest

from calgraph.estimation.errors import InputError
from calgraph.estimation.state import SharedState
from calgraph.estimation.state.rerun_sink import View, make_blueprint, open_recording, read_entity_rows


def test_recording_round_trips_through_rerun_reader(tmp_path):
    out = tmp_path / "run.rrd"
    state = SharedState()
    sink = open_recording("test", out=out, blueprint=make_blueprint([View("3d", "world"), View("series", "posegraph")]))
    state.add_sink(sink)
    for k in range(7):
        state.set_time(step=k)
        state.scalar("posegraph/cost", 1.0 / (k + 1))
    state.points("world/map/points", np.random.default_rng(0).normal(size=(20, 3)))
    state.strips("planning/obstacles", [np.array([[0, 0], [1, 0], [1, 1.0]])], closed=True)
    state.text("summary", "# done")
    assert not out.exists(), "the final name appears only when the sink closes"
    state.close()
    assert out.exists() and not list(tmp_path.glob("*.partial"))
    rows = read_entity_rows(out)
    assert rows["/posegraph/cost"] == 7
    assert rows["/world/map/points"] == 1
    assert rows["/planning/obstacles"] == 1
    assert rows["/summary"] == 1


def test_out_must_be_rrd_in_an_existing_directory(tmp_path):
    with pytest.raises(InputError, match=r"\.rrd"):
        open_recording("test", out=tmp_path / "x.txt")
    with pytest.raises(InputError, match="does not exist"):
        open_recording("test", out=tmp_path / "missing" / "x.rrd")


def _log_scene(rec, n: int = 30) -> None:
    import rerun as rr

    rng = np.random.default_rng(7)
    for k in range(n):
        rec.set_time("step", sequence=k)
        rec.log("world/points", rr.Points3D(rng.normal(size=(500, 3))))
        rec.log("posegraph/cost", rr.Scalars(1.0 / (k + 1)))


def _chunk_rows(path) -> dict[str, int]:
    """Rows per entity, blueprint and properties included (Rerun's own reader)."""
    from rerun.chunk import RrdReader

    rows: dict[str, int] = {}
    for chunk in RrdReader(str(path)).stream():
        rows[str(chunk.entity_path)] = rows.get(str(chunk.entity_path), 0) + int(chunk.num_rows)
    return rows


@pytest.mark.parametrize("pipes", [True, False], ids=["pipe", "direct"])
def test_the_recording_is_the_one_rerun_writes_itself(tmp_path, monkeypatch, pipes):
    """Through the pipe (or, where there is none, Rerun writing the temporary file) the file decodes to
    what ``rec.save`` writes for the same calls, has Rerun's footer and passes ``rerun rrd verify``."""
    import subprocess

    import rerun as rr
    import rerun_bindings

    from calgraph.estimation.state import rerun_sink

    monkeypatch.setattr(rerun_sink, "_PIPES", pipes)
    bp = make_blueprint([View("3d", "world"), View("series", "posegraph")])
    ours = tmp_path / "ours.rrd"
    sink = open_recording("t", out=ours, blueprint=bp, recording_id="same")
    _log_scene(sink.rec)
    sink.close()
    ref = tmp_path / "ref.rrd"
    rec = rr.RecordingStream("calgraph_t", recording_id="same")
    rec.save(ref, default_blueprint=bp)
    _log_scene(rec)
    rec.flush(timeout_sec=60.0)
    rec.disconnect()
    assert rerun_bindings.check_for_rrd_footer(str(ours))
    assert _chunk_rows(ours) == _chunk_rows(ref)
    assert abs(ours.stat().st_size - ref.stat().st_size) < 0.01 * ref.stat().st_size  # timestamps differ
    verify = subprocess.run(
        [rerun_sink._rerun_executable(), "rrd", "verify", str(ours)], capture_output=True, text=True, timeout=120
    )
    assert verify.returncode == 0, verify.stderr
    assert sorted(p.name for p in tmp_path.iterdir()) == ["ours.rrd", "ref.rrd"]


_FILL_UP = """
import sys, time, numpy as np
from calgraph.estimation.errors import InputError
from calgraph.estimation.state import SharedState
from calgraph.estimation.state.rerun_sink import open_recording
state = SharedState()
state.add_sink(open_recording("t", out=sys.argv[1] + "/big.rrd"))
rng = np.random.default_rng(0)
try:
    for k in range(60):  # 60 x 24 KB of points, ~1.4 MB: the 256 KiB disk fills up during the run
        state.set_time(step=k)
        state.points("world/points", rng.normal(size=(2000, 3)))  # raises once the copy failed
        time.sleep(0.1)  # a run that takes its time: 6 s, the disk is full after about 10 writes
    state.close()  # or here, if the copy fails after the last write
except InputError as exc:
    print(f"stopped at write {k}")
    sink = state.sinks[0]
    if not sink.closed:  # what the CLI does with a run that failed (cli._abandon)
        sink.rec.disconnect()
        sink.discard()
    print(exc)
    sys.exit(2)
"""


@pytest.mark.slow
def test_a_disk_that_fills_up_during_the_run(tmp_path):
    """A 256 KiB tmpfs filled by the recording itself, in a process of its own (a hang is a failure, not a
    stuck suite): the error names the file and says why, nothing is left, the run stops at its next
    write to the recording."""
    import os
    import subprocess
    import sys
    from pathlib import Path

    d = tmp_path / "small"
    d.mkdir()
    r = subprocess.run(["mount", "-t", "tmpfs", "-o", "size=256k", "tmpfs", str(d)], capture_output=True, text=True)
    if r.returncode != 0:
        pytest.skip(f"cannot mount a tmpfs here (needs root): {r.stderr.strip() or r.returncode}")
    try:
        root = Path(__file__).resolve().parents[3]
        p = subprocess.run(
            [sys.executable, "-c", _FILL_UP, str(d)],
            capture_output=True,
            text=True,
            timeout=120,
            env={**os.environ, "PYTHONPATH": str(root)},
        )
        assert p.returncode == 2, p.stderr
        assert "no space left on the device" in p.stdout and "big.rrd" in p.stdout and "--out" in p.stdout
        assert "Traceback" not in p.stderr
        assert int(p.stdout.split("stopped at write ")[1].split()[0]) < 55  # not only when it closes
        assert os.listdir(d) == []
    finally:
        subprocess.run(["umount", "-l", str(d)], check=False)
