import numpy as np
import pytest

from calgraph.estimation.errors import InputError
from calgraph.estimation.state import Scalar, SharedState, Write


class ListSink:
    def __init__(self) -> None:
        self.writes: list[Write] = []
        self.closed = 0

    def on_write(self, write: Write) -> None:
        self.writes.append(write)

    def close(self) -> None:
        self.closed += 1


def test_every_write_reaches_every_sink_in_order_with_its_clock():
    state = SharedState()
    a, b = ListSink(), ListSink()
    state.add_sink(a)
    state.add_sink(b)
    for k in range(4):
        state.set_time(step=k, time_s=0.5 * k)
        state.scalar("posegraph/cost", 10.0 - k)
    state.pose("world/robot", np.eye(4))
    state.close()
    for sink in (a, b):
        assert [w.index for w in sink.writes] == [0, 1, 2, 3, 4]
        assert [w.step for w in sink.writes] == [0, 1, 2, 3, 3]
        assert [w.time_s for w in sink.writes] == [0.0, 0.5, 1.0, 1.5, 1.5]
        assert sink.closed == 1
    values = [w.record.value for w in state.writes_under("posegraph") if isinstance(w.record, Scalar)]
    assert values == [10.0, 9.0, 8.0, 7.0]
    assert state.latest["posegraph/cost"].record.value == 7.0


def test_history_keeps_a_copy_not_the_callers_array():
    state = SharedState()
    pts = np.zeros((3, 3))
    state.points("world/map/points", pts)
    pts[:] = 1.0
    assert np.all(state.latest["world/map/points"].record.points == 0.0)


@pytest.mark.parametrize("path", ["nowhere/x", "", "World/x"])
def test_unknown_root_is_refused(path):
    with pytest.raises(InputError, match="entity path"):
        SharedState().scalar(path, 1.0)


def test_bad_shapes_name_the_entity():
    state = SharedState()
    with pytest.raises(InputError, match=r"world/robot"):
        state.pose("world/robot", np.eye(3))
    with pytest.raises(InputError, match=r"\(N, 2\) or \(N, 3\)"):
        state.points("world/map", np.zeros((4, 5)))
    with pytest.raises(InputError, match="finite"):
        state.set_time(time_s=float("nan"))
