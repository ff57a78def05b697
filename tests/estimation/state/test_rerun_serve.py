"""``--serve`` listens on 127.0.0.1 only (web viewer and gRPC), unless ``--bind``; every run stops (bounded)."""

from __future__ import annotations

import os
import signal
import socket
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import psutil
import pytest

from calgraph.estimation.errors import InputError
from calgraph.estimation.state import SharedState
from calgraph.estimation.state.rerun_sink import open_recording, serve_web

ROOT = Path(__file__).resolve().parents[3]


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return int(s.getsockname()[1])


def _non_loopback_ipv4() -> str | None:
    for addrs in psutil.net_if_addrs().values():
        for a in addrs:
            if a.family == socket.AF_INET and not a.address.startswith("127."):
                return str(a.address)
    return None


def _listening(pid: int) -> set[tuple[str, int]]:
    """(address, port) of every listening TCP socket of ``pid`` and its children."""
    procs = [psutil.Process(pid), *psutil.Process(pid).children(recursive=True)]
    out = set()
    for p in procs:
        for c in p.net_connections(kind="tcp"):
            if c.status == psutil.CONN_LISTEN:
                out.add((c.laddr.ip, c.laddr.port))
    return out


def _refused(host: str, port: int) -> bool:
    try:
        with socket.create_connection((host, port), timeout=2.0):
            return False
    except ConnectionRefusedError:
        return True


def test_serve_listens_on_loopback_only_and_stops_with_the_sink() -> None:
    web, grpc = _free_port(), _free_port()
    state = SharedState()
    sink = open_recording("test", serve=True, web_port=web, grpc_port=grpc)
    state.add_sink(sink)
    try:
        state.points("world/map/points", np.random.default_rng(0).normal(size=(20, 3)))
        server = sink.server
        assert server is not None
        sockets = {s for s in _listening(server.process.pid) if s[1] in (web, grpc)}
        assert sockets == {("127.0.0.1", web), ("127.0.0.1", grpc)}
        assert not _refused("127.0.0.1", web) and not _refused("127.0.0.1", grpc)
        other = _non_loopback_ipv4()
        if other is not None:
            assert _refused(other, web) and _refused(other, grpc)
        assert server.viewer_url == f"http://127.0.0.1:{web}?url=rerun%2Bhttp%3A%2F%2F127.0.0.1%3A{grpc}%2Fproxy"
    finally:
        state.close()
    assert server.process.wait(10) is not None
    assert _refused("127.0.0.1", web) and _refused("127.0.0.1", grpc)


def test_a_taken_port_or_a_bad_address_is_an_input_error() -> None:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        s.listen()
        with pytest.raises(InputError, match="already in use") as exc:
            serve_web(web_port=s.getsockname()[1], grpc_port=_free_port())
        assert exc.value.field == "--web-port"
    with pytest.raises(InputError, match="IP address") as exc:
        serve_web("localhost.example", _free_port(), _free_port())
    assert exc.value.field == "--bind"


def _serve_cli(*extra: str) -> tuple[subprocess.Popen[str], int, int]:
    web, grpc = _free_port(), _free_port()
    env = {**os.environ, "PYTHONPATH": str(ROOT)}
    cmd = [sys.executable, "-m", "calgraph", "plan", "--serve", "--web-port", str(web), "--grpc-port", str(grpc)]
    proc = subprocess.Popen(
        [*cmd, *extra], env=env, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, start_new_session=True
    )
    deadline = time.monotonic() + 60
    assert proc.stderr is not None
    while time.monotonic() < deadline:  # the CLI says "serving ..." once both servers listen
        line = proc.stderr.readline()
        if "serving the web viewer at" in line or line == "":
            break
    return proc, web, grpc


def _stop(proc: subprocess.Popen[str], sig: int) -> int:
    try:
        proc.send_signal(sig)
        return proc.wait(30)
    finally:
        if proc.poll() is None:
            os.killpg(proc.pid, signal.SIGKILL)
            proc.wait(10)


@pytest.mark.parametrize("sig", [signal.SIGINT, signal.SIGTERM])
def test_calgraph_serve_is_loopback_only_and_stops_on_a_signal(sig: int) -> None:
    proc, web, grpc = _serve_cli()
    try:
        sockets = {s for s in _listening(proc.pid) if s[1] in (web, grpc)}
        assert sockets == {("127.0.0.1", web), ("127.0.0.1", grpc)}
        other = _non_loopback_ipv4()
        if other is not None:
            assert _refused(other, web) and _refused(other, grpc)
        children = psutil.Process(proc.pid).children(recursive=True)
    finally:
        code = _stop(proc, sig)
    assert code == 0
    out = proc.stdout.read() if proc.stdout else ""
    assert out.startswith("vstar: length ")  # the result on stdout, as without --serve
    rest = proc.stderr.read() if proc.stderr else ""
    assert "ERROR" not in rest, rest  # the recording was flushed before the server stopped
    gone, alive = psutil.wait_procs(children, timeout=10)
    assert not alive, "the rerun server outlived calgraph"


def test_a_signal_to_the_whole_process_group_stops_calgraph_cleanly() -> None:
    """Ctrl-C in a terminal signals the whole foreground group: the server stops only after the flush."""
    proc, web, grpc = _serve_cli()
    children = psutil.Process(proc.pid).children(recursive=True)
    try:
        os.killpg(proc.pid, signal.SIGINT)
        assert proc.wait(30) == 0
    finally:
        _stop(proc, signal.SIGKILL)
    rest = proc.stderr.read() if proc.stderr else ""
    assert "ERROR" not in rest, rest
    gone, alive = psutil.wait_procs(children, timeout=10)
    assert not alive


@pytest.mark.slow
def test_the_server_dies_with_a_killed_calgraph() -> None:
    if not sys.platform.startswith("linux"):
        pytest.skip("parent-death signal is Linux only")
    proc, web, grpc = _serve_cli()
    children = psutil.Process(proc.pid).children(recursive=True)
    assert children
    proc.kill()
    proc.wait(10)
    gone, alive = psutil.wait_procs(children, timeout=10)
    assert not alive
    assert _refused("127.0.0.1", web)


@pytest.mark.slow
def test_bind_opens_the_given_address() -> None:
    other = _non_loopback_ipv4()
    if other is None:
        pytest.skip("no non-loopback IPv4 address on this machine")
    proc, web, grpc = _serve_cli("--bind", other)
    try:
        sockets = {s for s in _listening(proc.pid) if s[1] in (web, grpc)}
        assert sockets == {(other, web), (other, grpc)}
        assert not _refused(other, web)
        assert _refused("127.0.0.1", web)
    finally:
        assert _stop(proc, signal.SIGINT) == 0


def test_bind_without_serve_is_a_usage_error(cli) -> None:  # type: ignore[no-untyped-def]
    r = cli("plan", "--bind", "0.0.0.0")
    assert r.code == 2 and "--bind needs --serve" in r.stderr
