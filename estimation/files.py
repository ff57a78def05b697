"""Reading input files with named errors, writing files so that an interrupted run never leaves a
half-written one, and checking the keys of what was read.

Every input file is read through :func:`read_bytes` (text through :func:`read_text`, JSON
through :func:`load_json`): a missing file, a directory, a name too long, unreadable bytes, binary
content, a file over the size limit or JSON nested too deeply is an :class:`InputError` naming the
file, never a traceback.

Every output calgraph writes goes through :func:`write_atomic` (whole data) or :class:`AtomicFile`
(written in pieces: the Rerun recordings of :mod:`calgraph.estimation.state.rerun_sink`): the data go
to a temporary file in the target's directory, are flushed to disk, and the temporary file is
renamed over the target in one step. Every JSON (or YAML, or npz) reader checks the keys of each object it reads with
:func:`check_keys`, so that a key it does not know is an error naming the key's path, where it
belongs if it is a known key in the wrong place, and the keys accepted there. This module imports
nothing from the project but the errors, so every package may use it.
"""

from __future__ import annotations

import contextlib
import difflib
import errno
import json
import math
import os
import secrets
from collections.abc import Callable, Iterable, Iterator, Mapping
from pathlib import Path
from typing import Any, BinaryIO

import numpy as np

from calgraph.estimation.errors import InputError

__all__ = [
    "MAX_ABS_VALUE",
    "MAX_INPUT_BYTES",
    "MAX_JSON_DEPTH",
    "MAX_LINE_BYTES",
    "AtomicFile",
    "check_keys",
    "check_nesting",
    "check_output_path",
    "decode_text",
    "iter_line_blocks",
    "iter_lines",
    "open_input",
    "key_path",
    "number_array",
    "load_json",
    "read_bytes",
    "read_text",
    "temp_name",
    "to_jsonable",
    "write_atomic",
    "write_error",
]

#: default size limit of a text input file (bytes)
MAX_INPUT_BYTES = 1 << 30
#: default limit of one line of a streamed text file (bytes): CSV rows, JSON-lines records
MAX_LINE_BYTES = 1 << 20
#: largest magnitude of a coordinate or other number read from a file: beyond it float64 geometry
#: loses every sub-millimetre digit of a metre-scale scene and squares overflow soon after (1e308)
MAX_ABS_VALUE = 1e12
#: default limit of the nesting depth of a JSON (or YAML) document: lists and objects within each other
MAX_JSON_DEPTH = 64


def read_bytes(
    path: str | os.PathLike[str],
    *,
    max_bytes: int | None = MAX_INPUT_BYTES,
    what: str = "file",
    field: str | None = None,
) -> bytes:
    """The bytes of ``path``, or an :class:`InputError` naming the file for any reason it cannot be read.

    Parameters
    ----------
    path
        The file to read.
    max_bytes
        Refuse files larger than this (read at most ``max_bytes + 1`` bytes, so a device or a
        growing file cannot exhaust memory); None: no limit.
    what
        What the file is, for the messages (``"sweep spec"``).
    field
        The option or field that named the file (e.g. ``--input``), if any.
    """
    p = Path(path)
    with open_input(p, what=what, field=field) as f:
        try:
            raw = f.read() if max_bytes is None else f.read(max_bytes + 1)
        except OSError as exc:  # e.g. EISDIR on read, EIO
            raise InputError(f"cannot read the {what}: {exc.strerror or exc}", path=_short(p), field=field) from None
    if max_bytes is not None and len(raw) > max_bytes:
        raise InputError(f"the {what} is larger than the limit of {max_bytes} bytes", path=p, field=field)
    return raw


def open_input(path: str | os.PathLike[str], *, what: str = "file", field: str | None = None) -> BinaryIO:
    """``path`` opened for reading in binary mode, or an :class:`InputError` naming the file (missing, a
    directory, permission denied, a name too long, ...). Use it as a context manager."""
    p = Path(path)
    try:
        f = open(p, "rb")  # noqa: SIM115 - the caller closes it
    except FileNotFoundError:
        raise InputError(f"{what} not found", path=_short(p), field=field) from None
    except IsADirectoryError:
        raise InputError(f"is a directory; expected a {what}", path=_short(p), field=field) from None
    except PermissionError:
        raise InputError(f"permission denied: cannot read the {what}", path=_short(p), field=field) from None
    except OSError as exc:
        reason = "file name too long" if exc.errno == errno.ENAMETOOLONG else (exc.strerror or str(exc))
        raise InputError(f"cannot read the {what}: {reason}", path=_short(p), field=field) from None
    if os.path.isdir(p):  # some systems open a directory without complaint
        f.close()
        raise InputError(f"is a directory; expected a {what}", path=_short(p), field=field)
    return f


def iter_line_blocks(
    path: str | os.PathLike[str],
    *,
    block_bytes: int = 1 << 20,
    max_line_bytes: int = MAX_LINE_BYTES,
    what: str = "file",
    field: str | None = None,
) -> Iterator[tuple[int, list[str]]]:
    """Stream a UTF-8 text file in blocks of whole lines: ``(number of the block's first line, lines)``.

    The fast form of :func:`iter_lines` for readers that parse many short lines (CSV): memory is
    bounded by ``block_bytes + max_line_bytes``; a line longer than ``max_line_bytes`` and bytes that
    are not UTF-8 are an :class:`InputError` naming the file and line. Line endings are removed; a
    last line without a newline is included.
    """
    p = Path(path)
    with open_input(p, what=what, field=field) as f:
        first, offset, rest = 1, 0, b""
        while True:
            try:
                chunk = f.read(block_bytes)
            except OSError as exc:
                raise InputError(
                    f"cannot read the {what}: {exc.strerror or exc}", path=_short(p), field=field
                ) from None
            buf = rest + chunk
            cut = buf.rfind(b"\n") + 1 if chunk else len(buf)
            block, rest = buf[:cut], buf[cut:]
            if len(rest) > max_line_bytes:
                raise InputError(
                    f"line longer than the limit of {max_line_bytes} bytes",
                    path=_short(p),
                    line=first + block.count(b"\n"),
                    field=field,
                )
            if block:
                try:
                    text = block.decode("utf-8")
                except UnicodeDecodeError as exc:
                    at = first + block.count(b"\n", 0, exc.start)
                    decode_text(block, path=p, line=at, field=field, offset=offset)
                    raise  # pragma: no cover - decode_text raised
                lines = text.split("\n")  # "\n" only: line numbers are those of the file
                if lines[-1] == "":
                    lines.pop()
                lines = [line[:-1] if line.endswith("\r") else line for line in lines]
                yield first, lines
                first += len(lines)
                offset += len(block)
            if not chunk:
                return


def iter_lines(
    path: str | os.PathLike[str],
    *,
    max_line_bytes: int = MAX_LINE_BYTES,
    what: str = "file",
    field: str | None = None,
    keep_torn_tail: bool = True,
) -> Iterator[tuple[int, int, str | None]]:
    """Stream the lines of a UTF-8 text file: ``(line number, byte offset after the line, text)``.

    Memory is bounded by ``max_line_bytes``, whatever the file's size: a longer line is an
    :class:`InputError` naming the file and line; so are bytes that are not UTF-8 (the line is
    decoded on its own). The text has its line ending removed. When the file does not end in a
    newline, its last line is yielded as usual, or (``keep_torn_tail=False``) as ``None`` text: a line
    torn by a kill, for readers that ignore it.
    """
    p = Path(path)
    with open_input(p, what=what, field=field) as f:
        lineno, offset = 0, 0
        while True:
            try:
                raw = f.readline(max_line_bytes + 1)
            except OSError as exc:
                raise InputError(
                    f"cannot read the {what}: {exc.strerror or exc}", path=_short(p), field=field
                ) from None
            if not raw:
                return
            lineno += 1
            offset += len(raw)
            if len(raw) > max_line_bytes and not raw.endswith(b"\n"):
                raise InputError(
                    f"line longer than the limit of {max_line_bytes} bytes", path=_short(p), line=lineno, field=field
                )
            if not raw.endswith(b"\n") and not keep_torn_tail:
                yield lineno, offset, None
                return
            text = decode_text(raw, path=p, line=lineno, field=field, offset=offset - len(raw))
            text = text[:-1] if text.endswith("\n") else text
            yield lineno, offset, text[:-1] if text.endswith("\r") else text


def decode_text(
    raw: bytes,
    *,
    path: str | os.PathLike[str] | None = None,
    line: int | None = None,
    field: str | None = None,
    offset: int = 0,
) -> str:
    """``raw`` as UTF-8, or an :class:`InputError` naming the file and the line of the first bad byte.

    ``line`` is the line ``raw`` starts on and ``offset`` the file offset of its first byte, if it is
    one line of a larger file.
    """
    try:
        return raw.decode("utf-8")
    except UnicodeDecodeError as exc:
        at = line if line is not None else raw.count(b"\n", 0, exc.start) + 1
        raise InputError(
            f"not UTF-8 text (byte 0x{raw[exc.start]:02x} at offset {offset + exc.start}); is it a binary file?",
            path=None if path is None else _short(Path(path)),
            line=at,
            field=field,
        ) from None


def read_text(
    path: str | os.PathLike[str],
    *,
    max_bytes: int | None = MAX_INPUT_BYTES,
    what: str = "file",
    field: str | None = None,
) -> str:
    """The UTF-8 text of ``path`` (:func:`read_bytes`, then :func:`decode_text`): every failure an
    :class:`InputError` naming the file."""
    return decode_text(read_bytes(path, max_bytes=max_bytes, what=what, field=field), path=path, field=field)


def _short(p: Path) -> str:
    """The path for a message: names over 255 characters are shortened (the OS refused them anyway)."""
    s = str(p)
    return s if len(s) <= 255 else f"{s[:60]}...({len(s)} characters)...{s[-40:]}"


def check_nesting(
    obj: Any,
    *,
    max_depth: int = MAX_JSON_DEPTH,
    max_nodes: int | None = None,
    path: str | os.PathLike[str] | None = None,
) -> None:
    """Raise :class:`InputError` when ``obj`` nests lists/objects deeper than ``max_depth``, holds more
    than ``max_nodes`` values counting shared parts (YAML aliases) once per use, or contains itself.

    Iterative, and each distinct list or object is visited once, so an alias bomb costs time
    linear in the file, not in its expansion.
    """
    height: dict[int, int] = {}
    size: dict[int, int] = {}
    on_path: set[int] = set()
    stack: list[tuple[Any, int, bool]] = [(obj, 1, False)]
    while stack:
        o, d, leaving = stack.pop()
        if isinstance(o, dict):
            kids = list(o.values())
        elif isinstance(o, list):
            kids = o
        else:
            continue
        i = id(o)
        if leaving:
            on_path.discard(i)
            inner = [c for c in kids if isinstance(c, (dict, list))]
            height[i] = 1 + max((height[id(c)] for c in inner), default=0)
            size[i] = 1 + len(kids) - len(inner) + sum(size[id(c)] for c in inner)
            if max_nodes is not None and size[i] > max_nodes:
                raise InputError(
                    f"more than the limit of {max_nodes} values (counting each use of a YAML alias)", path=path
                )
            continue
        if i in on_path:
            raise InputError("a list or object contains itself (a recursive YAML alias)", path=path)
        if d + height.get(i, 1) - 1 > max_depth:
            raise InputError(f"lists and objects nested deeper than the limit of {max_depth}", path=path)
        if i in height:
            continue
        on_path.add(i)
        stack.append((o, d, True))
        stack.extend((c, d + 1, False) for c in kids if isinstance(c, (dict, list)))


def load_json(
    path: str | os.PathLike[str],
    *,
    max_bytes: int = MAX_INPUT_BYTES,
    max_depth: int = MAX_JSON_DEPTH,
    what: str = "file",
    field: str | None = None,
) -> Any:
    """Read and parse a JSON file through :func:`read_text`; bad JSON names its line.

    Raises :class:`InputError` for anything :func:`read_text` refuses, invalid JSON, numbers Python
    cannot hold (integers of more than 4300 digits) and nesting deeper than ``max_depth``.
    """
    text = read_text(path, max_bytes=max_bytes, what=what, field=field)
    try:
        obj = json.loads(text)
    except json.JSONDecodeError as exc:
        raise InputError(
            f"invalid JSON: {exc.msg} (column {exc.colno})", path=path, line=exc.lineno, field=field
        ) from None
    except RecursionError:
        raise InputError(
            f"invalid JSON: lists and objects nested deeper than the limit of {max_depth}", path=path, field=field
        ) from None
    except ValueError as exc:  # e.g. an integer literal over sys.get_int_max_str_digits()
        raise InputError(f"invalid JSON: {exc}", path=path, field=field) from None
    check_nesting(obj, max_depth=max_depth, path=path)
    return obj


def temp_name(final: str | os.PathLike[str]) -> Path:
    """A temporary name next to ``final``, unique per run: ``.NAME.PID.RANDOM.partial`` (hidden, and short
    enough for the file system even when NAME is near its 255-byte limit)."""
    p = Path(final)
    return p.with_name(f".{p.name[:100]}.{os.getpid()}.{secrets.token_hex(4)}.partial")


def write_error(
    exc: OSError, path: str | os.PathLike[str], *, field: str | None = None, what: str = "file"
) -> InputError:
    """The :class:`InputError` (exit 2) for a failed write of ``path``: the reason in words, the file named."""
    reasons = {
        errno.ENOSPC: "no space left on the device",
        errno.EDQUOT: "disk quota exceeded",
        errno.EROFS: "read-only file system",
        errno.EACCES: "permission denied",
        errno.EPERM: "permission denied",
        errno.ENAMETOOLONG: "file name too long",
        errno.ENOTDIR: "a component of the path is not a directory",
        errno.ENOENT: "the directory does not exist",
        errno.EISDIR: "is a directory",
        errno.EFBIG: "file too large",
    }
    reason = reasons.get(exc.errno or 0, exc.strerror or str(exc))
    return InputError(f"cannot write the {what}: {reason}", path=_short(Path(path)), field=field)


def check_output_path(path: str | os.PathLike[str], *, field: str | None = None, what: str = "file") -> Path:
    """Check, before a run does its work, that ``path`` can be written: its folder exists, is a folder
    and is writable, ``path`` is not a folder and its name fits the file system. Returns the path.

    An :class:`InputError` naming ``field`` otherwise (a full disk is found only when writing).
    """
    p = Path(path)
    parent = p.parent if str(p.parent) else Path(".")
    try:
        if len(os.fsencode(p.name)) > _name_max(parent):
            raise OSError(errno.ENAMETOOLONG, "File name too long")
        if not parent.exists():
            raise InputError(f"directory {_short(parent)!r} does not exist", path=_short(p), field=field)
        if not parent.is_dir():
            raise OSError(errno.ENOTDIR, "Not a directory")
        if p.is_dir():
            raise OSError(errno.EISDIR, "Is a directory")
        if not os.access(parent, os.W_OK):
            raise OSError(errno.EROFS if _read_only(parent) else errno.EACCES, "cannot write")
    except OSError as exc:
        raise write_error(exc, p, field=field, what=what) from None
    return p


def _name_max(folder: Path) -> int:
    try:
        return int(os.pathconf(folder if folder.is_dir() else ".", "PC_NAME_MAX"))
    except (OSError, ValueError):
        return 255


def _read_only(folder: Path) -> bool:
    try:
        return bool(os.statvfs(folder).f_flag & os.ST_RDONLY)
    except OSError:
        return False


class AtomicFile:
    """An output written in pieces under a temporary name and renamed over its target only when complete.

    The temporary file (:func:`temp_name`, next to ``path``, unique per run) is created at once and
    exclusively, so an unwritable folder is an error before anything is written. :meth:`write`
    appends bytes, :meth:`commit` flushes them to disk, checks the size (and whatever ``check``
    checks) and renames; :meth:`discard` removes the temporary file. Every failure (read-only,
    permission denied, no space left, ...) is an :class:`InputError` naming ``path`` and ``field``,
    and leaves neither the temporary file nor a changed target.
    """

    def __init__(self, path: str | os.PathLike[str], *, field: str | None = None, what: str = "file"):
        self.path = Path(path)
        self.field = field
        self.what = what
        self.tmp = temp_name(self.path)
        self.size = 0
        try:
            self._fd = os.open(self.tmp, os.O_WRONLY | os.O_CREAT | os.O_EXCL, 0o644)
        except OSError as exc:
            raise write_error(exc, self.path, field=field, what=what) from None

    def _error(self, exc: OSError) -> InputError:
        self.discard()
        return write_error(exc, self.path, field=self.field, what=self.what)

    def write(self, data: bytes | memoryview) -> None:
        """Append ``data``; a failed write removes the temporary file and raises :class:`InputError`."""
        if self._fd < 0:
            raise InputError(f"cannot write the {self.what}: already closed", path=_short(self.path), field=self.field)
        view = memoryview(data)
        try:
            while view:
                n = os.write(self._fd, view)
                view = view[n:]
                self.size += n
        except OSError as exc:
            raise self._error(exc) from None
        except BaseException:
            self.discard()
            raise

    def write_from(self, fd_in: int, max_bytes: int = 1 << 20) -> int:
        """Append up to ``max_bytes`` read from the descriptor ``fd_in`` (a pipe); returns the bytes
        moved, 0 at the end of the stream. Linux moves them in the kernel (``os.splice``: no copy
        through Python). A failed write removes the temporary file and raises :class:`InputError`."""
        if self._fd < 0:
            raise InputError(f"cannot write the {self.what}: already closed", path=_short(self.path), field=self.field)
        if _SPLICE:
            try:
                n = os.splice(fd_in, self._fd, max_bytes)
            except OSError as exc:
                if exc.errno not in (errno.EINVAL, errno.ENOSYS):  # EINVAL: not a pipe, or no splice here
                    raise self._error(exc) from None
            else:
                self.size += n
                return n
        data = os.read(fd_in, max_bytes)
        self.write(data)
        return len(data)

    def commit(self, check: Callable[[Path], None] | None = None) -> Path:
        """Flush to disk, check the size on disk, run ``check(temporary path)`` (it raises to refuse the
        file), rename over the target; returns the target. On any failure the temporary file is removed."""
        try:
            os.fsync(self._fd)
            written = os.fstat(self._fd).st_size
            os.close(self._fd)
            self._fd = -1
            if written != self.size:  # pragma: no cover - write() raises first on a full disk
                raise InputError(
                    f"cannot write the {self.what}: {written} of {self.size} bytes written",
                    path=_short(self.path),
                    field=self.field,
                )
            if check is not None:
                check(self.tmp)
            os.replace(self.tmp, self.path)
        except OSError as exc:
            raise self._error(exc) from None
        except BaseException:
            self.discard()
            raise
        return self.path

    def discard(self) -> None:
        """Close and remove the temporary file (if it is still there); the target is left as it was."""
        if self._fd >= 0:
            with contextlib.suppress(OSError):
                os.close(self._fd)
            self._fd = -1
        with contextlib.suppress(OSError):
            os.unlink(self.tmp)


#: whether :meth:`AtomicFile.write_from` can use ``os.splice`` (Linux, Python 3.10+)
_SPLICE = hasattr(os, "splice")


def write_atomic(path: str | os.PathLike[str], data: bytes | str, *, field: str | None = None) -> Path:
    """Write ``data`` (bytes, or text as UTF-8) to ``path`` atomically; returns the path.

    The data go to a temporary file next to ``path`` (:class:`AtomicFile`: :func:`temp_name`, unique
    per run, so two runs writing the same path never share one), are flushed to disk and checked
    complete (its size on disk is the data's), then the temporary file is renamed over ``path`` in one
    step. Every failure (the directory missing or not a directory, read-only, permission denied, a
    name too long, no space left) is an :class:`InputError` naming the file and ``field``; the
    temporary file is removed and the target is left as it was, also on Ctrl-C.
    """
    p = Path(path)
    parent = p.parent if str(p.parent) else Path(".")
    try:
        parent_is_dir = parent.is_dir()
    except OSError as exc:  # a name too long
        raise write_error(exc, p, field=field) from None
    if not parent_is_dir:
        raise InputError(f"directory {_short(parent)!r} does not exist", path=_short(p), field=field)
    if p.is_dir():
        raise InputError("cannot write the file: is a directory", path=_short(p), field=field)
    out = AtomicFile(p, field=field)
    try:
        out.write(data.encode("utf-8") if isinstance(data, str) else data)
    except BaseException:
        out.discard()
        raise
    return out.commit()


def number_array(
    value: Any,
    *,
    ndim: int | None = None,
    path: str | os.PathLike[str] | None = None,
    field: str | None = None,
    line: int | None = None,
    max_abs: float | None = MAX_ABS_VALUE,
) -> np.ndarray:
    """A parsed JSON (or YAML) value as a float array, checked before numpy sees it.

    ``value`` must be a number or a rectangular nested list of numbers (``ndim`` levels if given);
    booleans, strings, nulls and objects are refused, as are NaN, inf, integers too large for a float
    and magnitudes over ``max_abs`` (None: no limit). Every refusal is an :class:`InputError` naming
    the file, ``field`` and the index of the first bad entry (``entry [2][1]: expected a number``).
    """

    def bad(message: str, where: str) -> InputError:
        return InputError(f"entry {where}: {message}" if where else message, path=path, line=line, field=field)

    shape: list[int] = []
    probe = value
    while isinstance(probe, list):
        shape.append(len(probe))
        if not probe:
            break
        probe = probe[0]
    if ndim is not None and len(shape) != ndim:
        got = f"{len(shape)} level(s) of lists" if shape else f"a {_kind(value)}"
        raise bad(f"expected {ndim} level(s) of lists of numbers, got {got}", "")
    stack: list[tuple[Any, int, str]] = [(value, 0, "")]
    while stack:
        v, depth, where = stack.pop()
        if depth < len(shape):
            if not isinstance(v, list):
                raise bad(f"expected a list of {shape[depth]}, got a {_kind(v)}", where)
            if len(v) != shape[depth]:
                raise bad(f"ragged: a list of {len(v)} where the first has {shape[depth]}", where)
            stack.extend((x, depth + 1, f"{where}[{i}]") for i, x in reversed(list(enumerate(v))))
            continue
        if isinstance(v, bool) or not isinstance(v, (int, float)):
            shown = json.dumps(v)[:40] if isinstance(v, (str, list, dict)) or v is None else repr(v)
            raise bad(f"expected a number, got {shown}", where)
        if isinstance(v, int) and max_abs is None and v.bit_length() > 1023:
            raise bad("integer too large for a float", where)
        if isinstance(v, float) and not math.isfinite(v):
            raise bad(f"expected a finite number, got {v}", where)
        if max_abs is not None and abs(v) > max_abs:
            shown = (
                f"an integer of {len(str(abs(v)))} digits" if isinstance(v, int) and v.bit_length() > 64 else f"{v:g}"
            )
            raise bad(f"magnitude over the limit of {max_abs:g}, got {shown}", where)
    return np.asarray(value, dtype=float)


def _kind(v: Any) -> str:
    return {dict: "object", list: "list", str: "string", bool: "boolean"}.get(
        type(v), "null" if v is None else "number"
    )


def to_jsonable(x: Any) -> Any:
    """Numpy arrays and scalars to lists and floats; NaN and inf to None."""
    if isinstance(x, dict):
        return {str(k): to_jsonable(v) for k, v in x.items()}
    if isinstance(x, (list, tuple)):
        return [to_jsonable(v) for v in x]
    if isinstance(x, np.ndarray):
        return to_jsonable(x.tolist())
    if isinstance(x, (np.bool_, bool)):
        return bool(x)
    if isinstance(x, (np.integer, int)):
        return int(x)
    if isinstance(x, (np.floating, float)):
        v = float(x)
        return v if math.isfinite(v) else None
    return x


def key_path(where: str, key: object) -> str:
    """The path of ``key`` inside the object at ``where`` (``""`` for the top level): ``maps[0].stereo``."""
    return f"{where}.{key}" if where else str(key)


def check_keys(
    obj: Mapping[Any, Any],
    accepted: Iterable[str],
    *,
    where: str = "",
    path: str | os.PathLike[str] | None = None,
    belongs: Mapping[str, str] | None = None,
) -> None:
    """Raise :class:`InputError` for the first key of ``obj`` that is not in ``accepted``.

    Parameters
    ----------
    obj
        The object (a parsed JSON object, a YAML mapping, an npz's arrays) whose keys to check.
    accepted
        The keys allowed in this object; listed in the message, in this order.
    where
        The path of ``obj`` inside the file, e.g. ``"maps[0]"``; ``""`` for the top level. The
        error's field is the key's path (:func:`key_path`), e.g. ``maps[0].stereo``.
    path
        The file, for the message.
    belongs
        Keys known elsewhere in the format -> where they belong (e.g. ``{"stereo": "inside each
        map (maps[0], maps[1])"}``); such a key is reported as misplaced rather than unknown.
    """
    allowed = list(accepted)
    allowed_set = set(allowed)
    listed = ", ".join(allowed) if allowed else "none"
    here = f"in {where}" if where else "at the top level"
    for key in obj:
        if key in allowed_set:
            continue
        name = str(key)
        field = key_path(where, name)
        if belongs is not None and name in belongs:
            message = f"key {name!r} does not belong {here}: it belongs {belongs[name]}; accepted {here}: {listed}"
        else:
            close = difflib.get_close_matches(name, allowed, n=1)
            hint = f" (did you mean {close[0]!r}?)" if close else ""
            message = f"unknown key {name!r}{hint}; accepted {here}: {listed}"
        raise InputError(message, path=path, field=field)
