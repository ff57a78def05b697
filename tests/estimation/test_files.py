import errno
import os

import pytest

from calgraph.estimation.errors import InputError
from calgraph.estimation.files import write_atomic


def test_write_replaces_the_target_in_one_step_and_leaves_no_temporary(tmp_path):
    target = tmp_path / "out.txt"
    target.write_text("old")
    write_atomic(target, "new text")
    assert target.read_text() == "new text"
    write_atomic(target, b"\x00\x01")
    assert target.read_bytes() == b"\x00\x01"
    assert sorted(os.listdir(tmp_path)) == ["out.txt"]
    assert (target.stat().st_mode & 0o777) == 0o644


def test_a_failed_write_keeps_the_old_file(tmp_path, monkeypatch):
    target = tmp_path / "out.txt"
    target.write_text("old")

    def boom(*_a, **_k):
        raise OSError(errno.ENOSPC, "No space left on device")

    monkeypatch.setattr(os, "fsync", boom)
    with pytest.raises(InputError, match="no space left on the device") as e:  # exit 2 naming the file
        write_atomic(target, "new", field="--write")
    assert e.value.path == str(target) and e.value.field == "--write"
    assert target.read_text() == "old"
    assert sorted(os.listdir(tmp_path)) == ["out.txt"]


def test_missing_directory_is_an_input_error(tmp_path):
    with pytest.raises(InputError, match="does not exist"):
        write_atomic(tmp_path / "nope" / "x.txt", "x", field="--write")


# --- streaming readers and the number check (issue 16) ---------------------------------------------

import math  # noqa: E402

import numpy as np  # noqa: E402
from hypothesis import given, settings  # noqa: E402
from hypothesis import strategies as st  # noqa: E402

from calgraph.estimation.files import (  # noqa: E402
    MAX_ABS_VALUE,
    check_output_path,
    iter_line_blocks,
    iter_lines,
    number_array,
)


@settings(max_examples=40, deadline=None)
@given(
    lines=st.lists(st.text(alphabet="ab,1.é\r", max_size=30), max_size=40),
    end=st.booleans(),
    block=st.integers(1, 64),
)
def test_line_blocks_and_lines_agree_with_splitlines(tmp_path_factory, lines, end, block):
    """Whatever the block size, the lines and their numbers are those of str.splitlines on the whole text."""
    text = "\n".join(lines) + ("\n" if end and lines else "")
    p = tmp_path_factory.mktemp("l") / "f.txt"
    p.write_bytes(text.encode())
    want = text.split("\n")
    if want[-1] == "":
        want.pop()  # after the last newline, or an empty file
    want = [w.removesuffix("\r") for w in want]
    got: list[str] = []
    for first, ls in iter_line_blocks(p, block_bytes=block, max_line_bytes=10_000):
        assert first == len(got) + 1
        got += ls
    assert got == want
    streamed = list(iter_lines(p, max_line_bytes=10_000))
    assert [n for n, _, _ in streamed] == list(range(1, len(want) + 1))
    assert [t for _, _, t in streamed] == want
    assert streamed[-1][1] == len(text.encode()) if streamed else True


def test_a_long_line_names_its_line(tmp_path):
    p = tmp_path / "f.csv"
    p.write_bytes(b"1,2\n3,4\n" + b"5," * 600 + b"\n7,8\n")
    for read in (
        lambda: list(iter_line_blocks(p, block_bytes=64, max_line_bytes=1000)),
        lambda: list(iter_lines(p, max_line_bytes=1000)),
    ):
        with pytest.raises(InputError, match="line longer than the limit of 1000 bytes") as e:
            read()
        assert e.value.line == 3


def test_bad_utf8_names_its_line_and_file_offset(tmp_path):
    p = tmp_path / "f.txt"
    p.write_bytes(b"ok\nfine\nbad \xff here\n")
    for read in (lambda: list(iter_line_blocks(p, block_bytes=4)), lambda: list(iter_lines(p))):
        with pytest.raises(InputError, match="byte 0xff at offset 12") as e:
            read()
        assert e.value.line == 3


def test_a_torn_tail_is_reported_when_asked(tmp_path):
    p = tmp_path / "r.jsonl"
    p.write_bytes(b'{"a": 1}\n{"b": 2}\n{"c"')
    got = list(iter_lines(p, keep_torn_tail=False))
    assert got == [(1, 9, '{"a": 1}'), (2, 18, '{"b": 2}'), (3, 22, None)]


@pytest.mark.parametrize(
    ("value", "ndim", "says"),
    [
        ([[1, 2], [3]], 2, "entry [1]: ragged"),
        ([[1, "a"]], 2, 'entry [0][1]: expected a number, got "a"'),
        ([1, True], 1, "entry [1]: expected a number, got True"),
        ([1, None], 1, "entry [1]: expected a number, got null"),
        ([1, 10**400], 1, "entry [1]: magnitude over the limit of 1e+12, got an integer of 401 digits"),
        ([1e308], 1, "entry [0]: magnitude over the limit"),
        ([math.nan], 1, "entry [0]: expected a finite number, got nan"),
        ("identity", 2, "expected 2 level(s) of lists of numbers, got a string"),
        ([1, 2], 2, "expected 2 level(s) of lists of numbers, got 1 level(s)"),
        ({"x": 1}, 1, "got a object"),
    ],
)
def test_number_array_refuses_before_numpy(value, ndim, says):
    with pytest.raises(InputError) as e:
        number_array(value, ndim=ndim, path="f.json", field="points")
    assert says.replace("a object", "an object") in str(e.value).replace("a object", "an object")
    assert e.value.field == "points" and e.value.path == "f.json"


def test_number_array_passes_good_values_unchanged():
    a = number_array([[1, 2.5], [-MAX_ABS_VALUE, 0]], ndim=2)
    np.testing.assert_array_equal(a, np.array([[1, 2.5], [-MAX_ABS_VALUE, 0]]))
    assert number_array(3, ndim=0).shape == ()
    assert number_array([], ndim=1).shape == (0,)


def test_check_output_path(tmp_path):
    (tmp_path / "f").write_text("x")
    (tmp_path / "d").mkdir()
    assert check_output_path(tmp_path / "ok.txt") == tmp_path / "ok.txt"
    for bad, says in [
        (tmp_path / "f" / "x.txt", "not a directory"),
        (tmp_path / "d", "is a directory"),
        (tmp_path / ("n" * 256), "file name too long"),
        (tmp_path / "nope" / "x.txt", "does not exist"),
    ]:
        with pytest.raises(InputError, match=says) as e:
            check_output_path(bad, field="--write")
        assert e.value.field == "--write"


def test_atomic_file_in_pieces_from_bytes_and_from_a_pipe(tmp_path):
    """Pieces written by :meth:`AtomicFile.write` and :meth:`AtomicFile.write_from` (a pipe: ``os.splice``
    on Linux) end up in order, under the final name only after commit."""
    from calgraph.estimation.files import AtomicFile

    target = tmp_path / "out.bin"
    rng = np.random.default_rng(3)
    pieces = [rng.bytes(int(n)) for n in rng.integers(0, 200_000, size=7)]
    f = AtomicFile(target, field="--out")
    assert not target.exists() and f.tmp.exists()
    r, w = os.pipe()
    for k, piece in enumerate(pieces):
        if k % 2:
            f.write(piece)
            continue
        moved = 0
        while moved < len(piece):  # the pipe holds less than a piece: feed and drain in turns
            n = os.write(w, piece[moved : moved + 32768])
            got = 0
            while got < n:
                got += f.write_from(r, 1 << 20)
            moved += n
    os.close(w)
    assert f.write_from(r) == 0  # the end of the stream
    os.close(r)
    assert not target.exists()
    f.commit()
    assert target.read_bytes() == b"".join(pieces)
    assert os.listdir(tmp_path) == ["out.bin"]


def test_atomic_file_refused_by_its_check_leaves_nothing(tmp_path):
    from calgraph.estimation.files import AtomicFile

    target = tmp_path / "x.rrd"
    target.write_text("old")
    f = AtomicFile(target)
    f.write(b"partial")

    def refuse(tmp):
        assert tmp.read_bytes() == b"partial"  # the check sees the flushed temporary file
        raise InputError("incomplete", path=str(target))

    with pytest.raises(InputError, match="incomplete"):
        f.commit(check=refuse)
    assert os.listdir(tmp_path) == ["x.rrd"] and target.read_text() == "old"


def test_atomic_file_write_error_removes_the_temporary_file(tmp_path, monkeypatch):
    from calgraph.estimation import files

    f = files.AtomicFile(tmp_path / "y.bin", field="--out", what="recording")
    f.write(b"a" * 10)

    def full(*_a, **_k):
        raise OSError(errno.ENOSPC, "No space left on device")

    monkeypatch.setattr(os, "write", full)
    with pytest.raises(InputError, match=r"cannot write the recording: no space left on the device") as e:
        f.write(b"b")
    assert "y.bin" in str(e.value) and "--out" in str(e.value)
    assert os.listdir(tmp_path) == []
