"""The Rerun sink: every write into the shared state becomes a Rerun log call.

The entity tree (entity paths, colours, blueprint views) is documented in
:mod:`calgraph.estimation.state.layout`, whose writers fill the state this sink observes.
:func:`make_blueprint` turns the layout's :class:`~calgraph.estimation.state.layout.View` lists into a
Rerun blueprint.

Timelines: ``step`` (sequence: station, iteration or frame index) on every
write, and ``time`` (duration, simulated seconds) where the writer set one.

A recording written to a file is written under a temporary name unique to the run
(``.NAME.rrd.PID.RANDOM.partial``, :class:`calgraph.estimation.files.AtomicFile`, so two runs writing
the same file never share one) and renamed when the sink closes, only once Rerun's own check
finds the file complete (its RRD footer, written last). Rerun's file writer does not write that
file itself: it writes into a pipe (``/dev/fd/N``), and a thread of this module copies the bytes
into the temporary file with ordinary ``os.write`` calls. A write that fails there (no space left,
a quota) is an ``OSError`` of ours: the temporary file is removed at once, the rest of the stream is
read and dropped so Rerun's writer never blocks, and the sink's next write (or its closing) raises. (Rerun 0.41's own
writer, given the file, could stall for good on a full disk.) The bytes are Rerun's, unchanged: the
file is the one ``rec.save`` writes. A write that fails (the folder missing, read-only or a file, a
name too long, no space left) is an :class:`~calgraph.estimation.errors.InputError` naming
``--out``, and leaves neither the final nor the temporary file; so does an interrupted run (the CLI
removes the temporary file).
"""

from __future__ import annotations

import contextlib
import os
import select
import socket
import subprocess
import sys
import threading
import time
import uuid
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
import rerun as rr
import rerun.blueprint as rrb

from calgraph.estimation.errors import InputError
from calgraph.estimation.files import AtomicFile, write_error
from calgraph.estimation.geometry import quat_wxyz_from_matrix
from calgraph.estimation.state.layout import View
from calgraph.estimation.state.store import (
    Calibration,
    Camera,
    Covariances,
    Image,
    LineStrips,
    Points,
    Pose,
    RangeImage,
    Scalar,
    Text,
    Write,
)

__all__ = ["RerunSink", "View", "WebServer", "make_blueprint", "open_recording", "read_entity_rows", "serve_web"]

#: default address and ports of ``--serve`` (the web viewer over HTTP, the recording over gRPC)
SERVE_BIND = "127.0.0.1"
WEB_PORT = 9090
GRPC_PORT = 9876


def make_blueprint(views: Sequence[View], *, grid: bool = False) -> rrb.Blueprint:
    """A blueprint with one view per entry: the first large on the left and the rest stacked on the
    right, or (``grid``) all in an even grid."""
    made: list[Any] = []
    for v in views:
        name = v.name or v.origin
        if v.kind == "3d":
            made.append(rrb.Spatial3DView(origin=v.origin, name=name))
        elif v.kind == "2d":
            made.append(rrb.Spatial2DView(origin=v.origin, name=name))
        elif v.kind == "series":
            made.append(rrb.TimeSeriesView(origin=v.origin, name=name))
        elif v.kind == "text":
            made.append(rrb.TextDocumentView(origin=v.origin, name=name))
        else:
            raise InputError(f"unknown view kind {v.kind!r}", field="view")
    if len(made) == 1:
        return rrb.Blueprint(made[0], collapse_panels=False)
    if grid:
        return rrb.Blueprint(rrb.Grid(*made))
    return rrb.Blueprint(rrb.Horizontal(made[0], rrb.Vertical(*made[1:]), column_shares=[2, 1]))


def _rotation_quat_xyzw(R: np.ndarray) -> list[float]:
    w, x, y, z = quat_wxyz_from_matrix(R)
    return [float(x), float(y), float(z), float(w)]


def _covariance_ellipsoid(cov3: np.ndarray, n_sigma: float) -> tuple[np.ndarray, list[float]]:
    vals, vecs = np.linalg.eigh(0.5 * (cov3 + cov3.T))
    if np.linalg.det(vecs) < 0:
        vecs[:, 0] *= -1
    half = n_sigma * np.sqrt(np.clip(vals, 0.0, None))
    return half, _rotation_quat_xyzw(vecs)


class RerunSink:
    """Logs every :class:`~calgraph.estimation.state.store.Write` to a Rerun recording stream.

    Use :func:`open_recording` to make one that writes a file, spawns a viewer
    or serves the web viewer.
    """

    def __init__(
        self,
        rec: rr.RecordingStream,
        *,
        pipe: _PipeWriter | _DirectWriter | None = None,
        server: WebServer | None = None,
    ):
        self.rec: Any = rec
        self._pipe = pipe
        self._partial = None if pipe is None else pipe.file.tmp
        self._final = None if pipe is None else pipe.file.path
        self.server = server
        self.closed = False

    def on_write(self, write: Write) -> None:
        pipe = self._pipe
        if isinstance(pipe, _PipeWriter) and pipe.error is not None:
            raise pipe.error  # the recording cannot be written (no space left): stop the run now
        rec = self.rec
        rec.set_time("step", sequence=write.step)
        if write.time_s is not None:
            rec.set_time("time", duration=write.time_s)
        r = write.record
        if isinstance(r, Pose):
            T = r.T_parent_child
            rec.log(r.path, rr.Transform3D(translation=T[:3, 3], quaternion=_rotation_quat_xyzw(T[:3, :3])))
            rec.log(r.path, rr.TransformAxes3D(r.axis_length_m))
        elif isinstance(r, Points):
            pts = r.points
            kw: dict[str, Any] = {}
            if r.colors is not None:
                kw["colors"] = r.colors
            if r.radii_m is not None:
                kw["radii"] = r.radii_m
            if r.labels is not None:
                kw["labels"] = list(r.labels)
            if pts.shape[1] == 2:
                rec.log(r.path, rr.Points2D(pts, **kw))
            else:
                rec.log(r.path, rr.Points3D(pts, **kw))
        elif isinstance(r, LineStrips):
            strips = [np.vstack([s, s[:1]]) if r.closed and len(s) > 2 else s for s in r.strips]
            kw = {}
            if r.colors is not None:
                kw["colors"] = r.colors
            if r.radius_m is not None:
                kw["radii"] = r.radius_m
            if strips and strips[0].shape[1] == 2:
                rec.log(r.path, rr.LineStrips2D(strips, **kw))
            else:
                rec.log(r.path, rr.LineStrips3D(strips, **kw))
        elif isinstance(r, Image):
            rec.log(r.path, rr.Image(r.image) if r.image.ndim == 3 else rr.Image(np.asarray(r.image, dtype=np.float32)))
        elif isinstance(r, RangeImage):
            T = r.T_world_cam
            rec.log(r.path, rr.Transform3D(translation=T[:3, 3], quaternion=_rotation_quat_xyzw(T[:3, :3])))
            h, w = r.range_m.shape
            if r.K is not None:
                rec.log(r.path, rr.Pinhole(image_from_camera=r.K, width=w, height=h))
            depth = np.nan_to_num(r.range_m, nan=0.0).astype(np.float32)
            rec.log(f"{r.path}/range", rr.DepthImage(depth, meter=1.0))
            if r.confidence is not None:
                rec.log(f"{r.path}/confidence", rr.Image(np.asarray(r.confidence, dtype=np.float32)))
        elif isinstance(r, Camera):
            T = r.T_parent_cam
            rec.log(r.path, rr.Transform3D(translation=T[:3, 3], quaternion=_rotation_quat_xyzw(T[:3, :3])))
            rec.log(
                r.path, rr.Pinhole(image_from_camera=r.K, width=r.width, height=r.height, image_plane_distance=0.05)
            )
        elif isinstance(r, Calibration):
            T = r.T
            rec.log(r.path, rr.Transform3D(translation=T[:3, 3], quaternion=_rotation_quat_xyzw(T[:3, :3])))
            rec.log(r.path, rr.TransformAxes3D(0.05))
            if r.covariance is not None:
                half, q = _covariance_ellipsoid(np.asarray(r.covariance)[3:, 3:], 3.0)
                # The translation covariance is in the body frame of T (right perturbation).
                rec.log(
                    f"{r.path}/covariance_3sigma",
                    rr.Ellipsoids3D(half_sizes=[half], quaternions=[q], centers=[[0, 0, 0]]),
                )
        elif isinstance(r, Covariances):
            halves, quats = [], []
            for c in r.covariances:
                h, q = _covariance_ellipsoid(np.asarray(c), r.n_sigma)
                halves.append(h)
                quats.append(q)
            rec.log(r.path, rr.Ellipsoids3D(centers=r.centers, half_sizes=halves, quaternions=quats))
        elif isinstance(r, Scalar):
            rec.log(r.path, rr.Scalars(r.value))
        elif isinstance(r, Text):
            media = rr.MediaType.MARKDOWN if r.markdown else rr.MediaType.TEXT
            rec.log(r.path, rr.TextDocument(r.text, media_type=media))
        else:  # pragma: no cover - the Record union is closed
            raise TypeError(f"no Rerun mapping for {type(r).__name__}")

    def close(self) -> None:
        """Flush and finalise; a file recording is checked complete and renamed to its final name only now.

        Raises :class:`InputError` (field ``--out``) when a write failed (no space left: the message
        says so) or the file is incomplete (no RRD footer: the file was removed under us) or cannot be
        renamed; the temporary file is removed then, and no file has the final name.
        """
        if self.closed:
            return
        self.closed = True
        pipe = self._pipe
        flush_error: Exception | None = None
        try:
            if pipe is not None:
                try:
                    self.rec.flush(timeout_sec=60.0)
                except RuntimeError as exc:  # the SDK's writer failed (our side of the pipe never refuses data)
                    flush_error = exc
            self.rec.disconnect()  # a file recording: Rerun writes the footer and closes its end of the pipe
        finally:
            if self.server is not None:
                self.server.stop()
            self.release(cleanup=False)
        if pipe is None:
            return
        try:
            pipe.finish()
            final = pipe.file.path
            pipe.file.commit(check=lambda tmp: _check_complete(tmp, final, flush_error))
        except BaseException:
            self.discard()
            raise
        _end_orphaned_threads()  # only now: the file writer finished, its footer is there

    def release(self, *, cleanup: bool = True) -> None:
        """Drop the (disconnected) stream and, with ``cleanup``, let the SDK end its threads: Rerun 0.41
        joins a closed stream's batcher and writer threads only when told to clean up orphaned
        recordings, so a process that records many runs (the fuzz suite) kept four threads per run;
        two remain (the stream of the default blueprint, which the SDK holds itself). No clean-up
        while a failed run's stream may still be writing (it flushes without a timeout)."""
        self.rec = None
        if cleanup:
            _end_orphaned_threads()

    def discard(self) -> None:
        """Remove the temporary file of a recording that will not get its final name (if it exists)."""
        if self._pipe is not None:
            self._pipe.discard()


class _PipeWriter:
    """Rerun's file writer writes into a pipe; a thread copies what it reads into an :class:`AtomicFile`.

    Memory is bounded by one read (:data:`_READ_BYTES`) whatever the recording's size. The first write
    error (an :class:`InputError` naming the file: no space left, ...) removes the temporary file and
    is kept for :meth:`finish`; the thread goes on reading (and dropping) until Rerun closes its end,
    so Rerun's writer never blocks on a full pipe.
    """

    def __init__(self, final: Path):
        self.file = AtomicFile(final, field="--out", what="recording")
        self.error: BaseException | None = None
        self._lock = threading.Lock()
        self._dropping = False
        try:
            self._r, self._w = os.pipe()
        except OSError as exc:
            self.file.discard()
            raise write_error(exc, final, field="--out", what="recording") from None
        with contextlib.suppress(OSError, AttributeError):  # Linux: a larger pipe, fewer wake-ups
            import fcntl

            fcntl.fcntl(self._w, fcntl.F_SETPIPE_SZ, 1 << 20)  # type: ignore[attr-defined]
        self._thread = threading.Thread(target=self._pump, name="calgraph-rrd-writer", daemon=True)
        self._thread.start()

    @property
    def path_for_rerun(self) -> str:
        """The name under which Rerun opens the pipe's write end (a second descriptor of it)."""
        return f"/dev/fd/{self._w}"

    def opened(self) -> None:
        """Rerun has opened the pipe: close our own write end, so the reader sees the end of the stream
        exactly when Rerun closes its one."""
        if self._w >= 0:
            os.close(self._w)
            self._w = -1

    def _pump(self) -> None:
        poll = select.poll()  # not select.select: no limit on the descriptor's number
        poll.register(self._r, select.POLLIN)
        try:
            while True:
                poll.poll()  # wait for data (or the end) without holding the lock
                with self._lock:  # discard() cannot close the file in the middle of a write
                    if not self._dropping:
                        try:
                            if self.file.write_from(self._r, _READ_BYTES) == 0:
                                return
                            continue
                        except BaseException as exc:  # InputError naming the file (its temporary file is gone)
                            self.error = exc
                            self._dropping = True
                if not os.read(self._r, _READ_BYTES):  # dropping: read to the end, so Rerun never blocks
                    return
        finally:
            os.close(self._r)

    def finish(self, timeout_s: float = 120.0) -> None:
        """Wait until Rerun has closed its end and every byte is copied; raise the write error, if any."""
        self.opened()
        self._thread.join(timeout_s)
        if self._thread.is_alive():
            self.discard()
            raise InputError(
                f"cannot write the recording: Rerun's file writer did not finish within {timeout_s:g} s",
                path=str(self.file.path),
                field="--out",
            )
        if self.error is not None:
            raise self.error

    def discard(self) -> None:
        """Drop the recording: remove the temporary file, read and drop whatever Rerun still writes."""
        self.opened()
        with self._lock:
            self._dropping = True
            self.file.discard()


class _DirectWriter:
    """Where no pipe can be named (no ``/dev/fd``: Windows), Rerun writes the temporary file itself;
    it is still renamed only when complete, but a disk that fills up during the run may stall Rerun's
    writer there."""

    def __init__(self, final: Path):
        self.file = AtomicFile(final, field="--out", what="recording")
        self.path_for_rerun = str(self.file.tmp)

    def opened(self) -> None:
        pass

    def finish(self, timeout_s: float = 120.0) -> None:
        try:
            self.file.size = self.file.tmp.stat().st_size  # what Rerun wrote
        except OSError:  # removed under us: the completeness check refuses it
            pass

    def discard(self) -> None:
        self.file.discard()


#: bytes read from the pipe at a time (the pipe holds up to 1 MiB on Linux)
_READ_BYTES = 1 << 20


def _end_orphaned_threads() -> None:
    """The SDK's clean-up of recordings nothing references (their batcher and writer threads end)."""
    import rerun_bindings

    rerun_bindings.flush_and_cleanup_orphaned_recordings()


def _check_complete(partial: Path, final: Path, flush_error: Exception | None) -> None:
    """Raise :class:`InputError` unless ``partial`` is a complete recording (Rerun finds its RRD footer)."""
    import rerun_bindings

    try:
        complete = partial.is_file() and bool(rerun_bindings.check_for_rrd_footer(str(partial)))
    except Exception:  # the reader refused the file: it is not a complete recording
        complete = False
    if complete:  # the footer is written last, after every chunk: its presence means nothing was lost
        return
    reason = "the file is incomplete (no RRD footer)"
    try:
        st = os.statvfs(partial.parent)
        if st.f_bavail == 0 or (flush_error is not None and st.f_bavail * st.f_frsize < 1 << 20):
            reason = "no space left on the device; the recording is incomplete"
    except OSError:
        pass
    if flush_error is not None and "no space" not in reason:
        reason = f"{reason}: {flush_error}"
    raise InputError(f"cannot write the recording: {reason}", path=str(final), field="--out")


def _rerun_executable() -> str:
    """The ``rerun`` viewer binary shipped in the rerun-sdk wheel (``rerun_cli/rerun``), else ``rerun`` on PATH."""
    import importlib.util
    import shutil

    spec = importlib.util.find_spec("rerun_cli")
    if spec is not None and spec.origin is not None:
        exe = Path(spec.origin).parent / ("rerun.exe" if sys.platform.startswith("win") else "rerun")
        if exe.is_file():
            return str(exe)
    found = shutil.which("rerun")
    if found is None:
        raise InputError("the rerun viewer binary was not found (install rerun-sdk)", field="--serve")
    return found


def _connect_host(bind: str) -> str:
    """The address a local client uses to reach a server bound to ``bind`` (loopback for the wildcards)."""
    return {"0.0.0.0": "127.0.0.1", "::": "::1", "": "127.0.0.1"}.get(bind, bind)  # noqa: S104


def _url_host(host: str) -> str:
    return f"[{host}]" if ":" in host else host


@dataclass
class WebServer:
    """A ``rerun --serve-web`` process: the web viewer (HTTP) and the recording's gRPC proxy on ``bind``.

    rerun-sdk 0.41's own ``serve_web_viewer`` always listens on every interface (0.0.0.0) and has no
    address parameter (rerun issue #5882); the ``rerun`` binary's ``--bind`` applies to both servers.
    """

    process: subprocess.Popen[bytes]
    bind: str
    web_port: int
    grpc_port: int

    @property
    def grpc_url(self) -> str:
        """Where the SDK (and a native viewer) connects: ``rerun+http://HOST:PORT/proxy``."""
        return f"rerun+http://{_url_host(_connect_host(self.bind))}:{self.grpc_port}/proxy"

    @property
    def viewer_url(self) -> str:
        """The web viewer's address, opening this recording."""
        from urllib.parse import quote

        host = _url_host(_connect_host(self.bind))
        return f"http://{host}:{self.web_port}?url={quote(self.grpc_url, safe='')}"

    def stop(self, timeout_s: float = 5.0) -> None:
        """Terminate the server process (kill it if it does not exit within ``timeout_s``)."""
        if self.process.poll() is None:
            self.process.terminate()
            try:
                self.process.wait(timeout_s)
            except subprocess.TimeoutExpired:
                self.process.kill()
                self.process.wait(timeout_s)


def _die_with_parent() -> None:  # pragma: no cover - runs in the child, between fork and exec
    """Linux: ask for SIGTERM when the parent exits (``prctl(PR_SET_PDEATHSIG)``), so no server outlives it."""
    import ctypes
    import signal

    ctypes.CDLL(None).prctl(1, int(signal.SIGTERM))


def _accepts(host: str, port: int) -> bool:
    try:
        with socket.create_connection((host, port), timeout=0.2):
            return True
    except OSError:
        return False


def serve_web(
    bind: str = SERVE_BIND, web_port: int = WEB_PORT, grpc_port: int = GRPC_PORT, *, timeout_s: float = 20.0
) -> WebServer:
    """Start the web viewer on ``bind:web_port`` and its gRPC proxy on ``bind:grpc_port``; wait until both listen.

    ``bind`` is an IP address (default loopback only; ``0.0.0.0`` or ``::`` for every interface).
    :class:`InputError` (field ``--serve``) if a port is taken or the server does not start in ``timeout_s``.
    """
    try:
        socket.getaddrinfo(bind, None, flags=socket.AI_NUMERICHOST)
    except socket.gaierror:
        raise InputError(f"expected an IP address, got {bind!r}", field="--bind") from None
    host = _connect_host(bind)
    for port, option in ((web_port, "--web-port"), (grpc_port, "--grpc-port")):
        if not 0 < port < 65536:
            raise InputError(f"expected a port 1..65535, got {port}", field=option)
        if _accepts(host, port):
            raise InputError(f"port {port} on {bind} is already in use", field=option)
    cmd = [
        _rerun_executable(),
        "--serve-web",
        "--bind",
        bind,
        "--port",
        str(grpc_port),
        "--web-viewer-port",
        str(web_port),
    ]
    env = {**os.environ, "RUST_LOG": "warn"}
    # Its own session, so that Ctrl-C (SIGINT to the terminal's process group) reaches calgraph only,
    # which then flushes the recording and stops the server; on Linux it also dies with calgraph.
    proc = subprocess.Popen(
        cmd,
        stdin=subprocess.DEVNULL,
        stdout=subprocess.DEVNULL,
        stderr=None,
        env=env,
        start_new_session=True,
        preexec_fn=_die_with_parent if sys.platform.startswith("linux") else None,  # noqa: PLW1509
    )
    server = WebServer(proc, bind, web_port, grpc_port)
    deadline = time.monotonic() + timeout_s
    while not (_accepts(host, grpc_port) and _accepts(host, web_port)):
        if proc.poll() is not None or time.monotonic() > deadline:
            server.stop()
            raise InputError(
                f"the rerun web viewer did not start on {bind} (ports {web_port}, {grpc_port})", field="--serve"
            )
        time.sleep(0.05)
    return server


def open_recording(
    job: str,
    *,
    out: str | os.PathLike[str] | None = None,
    spawn: bool = False,
    serve: bool = False,
    bind: str = SERVE_BIND,
    web_port: int = WEB_PORT,
    grpc_port: int = GRPC_PORT,
    blueprint: rrb.Blueprint | None = None,
    recording_id: str | None = None,
) -> RerunSink:
    """Open a Rerun recording for ``job`` and wrap it in a sink.

    Parameters
    ----------
    job
        The job's name; the application id is ``calgraph_<job>``.
    out
        File to write (``.rrd``). Written under a temporary name unique to the run, checked complete
        and renamed on close (see the module docstring).
    spawn
        Open a native viewer instead of writing a file.
    serve
        Serve the web viewer instead of writing a file: HTTP on ``bind:web_port``, the recording over
        gRPC on ``bind:grpc_port`` (see :func:`serve_web`; the sink's ``server`` stops with it).
    bind, web_port, grpc_port
        Address (default loopback only) and ports of ``serve``.
    blueprint
        Layout sent with the recording.
    recording_id
        Stable id (e.g. derived from the seed); random if None.
    """
    rec = rr.RecordingStream(f"calgraph_{job}", recording_id=recording_id or str(uuid.uuid4()))
    if spawn:
        rec.spawn(default_blueprint=blueprint)
        return RerunSink(rec)
    if serve:
        server = serve_web(bind, web_port, grpc_port)
        rec.connect_grpc(server.grpc_url, default_blueprint=blueprint)
        return RerunSink(rec, server=server)
    if out is None:
        out = f"{job}.rrd"
    final = Path(out)
    if final.suffix != ".rrd":
        raise InputError(f"recording file must end in .rrd, got {final.name[:80]!r}", field="--out")
    try:
        parent = final.parent if str(final.parent) else Path(".")
        if not parent.exists():
            raise InputError(f"directory {str(parent)[:200]!r} does not exist", field="--out")
        if not parent.is_dir():
            raise InputError(f"{str(parent)[:200]!r} is not a directory", field="--out")
        if final.is_dir():
            raise InputError(f"{str(final)[:200]!r} is a directory; expected a file name ending in .rrd", field="--out")
        # The temporary file is created now (exclusively: it is this run's), so that an unwritable
        # folder is an error before the run, with the OS's reason.
        pipe: _PipeWriter | _DirectWriter = _PipeWriter(final) if _PIPES else _DirectWriter(final)
    except OSError as exc:
        raise write_error(exc, final, field="--out", what="recording") from None
    sink = RerunSink(rec, pipe=pipe)
    try:
        rec.save(pipe.path_for_rerun, default_blueprint=blueprint)
        pipe.opened()
    except BaseException as exc:
        sink.closed = True
        rec.disconnect()
        pipe.discard()
        if isinstance(exc, RuntimeError):  # "Failed to create file: ..."
            raise InputError(f"cannot write the recording: {exc}", path=str(final), field="--out") from None
        raise
    return sink


#: whether Rerun can be given a pipe by name (``/dev/fd/N``: Linux, macOS, the BSDs)
_PIPES = os.path.isdir("/dev/fd") and not sys.platform.startswith("win")


def read_entity_rows(path: str | os.PathLike[str]) -> dict[str, int]:
    """Read an .rrd back with Rerun's own reader: rows per entity path.

    Blueprint and property entities (``/__...``) are left out.
    """
    from rerun.chunk import RrdReader

    counts: dict[str, int] = {}
    for chunk in RrdReader(str(path)).stream():
        p = str(chunk.entity_path)
        if p.startswith("/__"):
            continue
        counts[p] = counts.get(p, 0) + int(chunk.num_rows)
    return counts
