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
