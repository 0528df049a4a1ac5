"""Bearer-token protection, the loopback rule, and settings from flags and environment."""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

from service.settings import Settings

ARCH = [{"type": "cube", "x": 80.0, "y": 110.0}, {"type": "beam", "x": 100.0, "y": 90.0}]


def test_token_protects_changes_only(spawn, tmp_path: Path) -> None:  # type: ignore[no-untyped-def]
    token_file = tmp_path / "token"
    token_file.write_text("s3cret-token\n")
    s = spawn("--token-file", str(token_file))
    learn = {"cell": "a", "objects": ARCH}
    with s.client() as anon, s.client("wrong") as wrong, s.client("s3cret-token") as ok:
        for c in (anon, wrong):
            r = c.post("/observe", json=learn)
            assert r.status_code == 401 and r.json()["error"] == "unauthorized"
            assert r.headers["www-authenticate"] == "Bearer"
            assert c.post("/cells/b").status_code == 401
            assert c.post("/demonstrations", json={"cell": "a", "frames": [{"objects": ARCH}]}).status_code == 401
        assert anon.get("/cells").json() == []  # nothing was created by the refused requests
        assert ok.post("/observe", json=learn).status_code == 200
        # Reads and recognize stay open.
        assert anon.get("/cells/a").status_code == 200
        assert anon.get("/cells/a/categories").status_code == 200
        assert anon.post("/observe", json={**learn, "mode": "recognize"}).status_code == 200
        assert anon.get("/cells/a/export").status_code == 200
        for method, path in (("POST", "/cells/a/reset"), ("DELETE", "/cells/a"), ("POST", "/cells/a/import")):
            assert anon.request(method, path, content=b"x").status_code == 401
        assert anon.get("/cells/a").json()["observations"] == 1
        assert ok.post("/cells/a/reset").status_code == 200
        assert ok.delete("/cells/a").status_code == 204


def test_protect_reads(spawn) -> None:  # type: ignore[no-untyped-def]
    s = spawn("--protect-reads", env={"ARTGRID_API_TOKEN": "t0ken"})
    with s.client() as anon, s.client("t0ken") as ok:
        assert ok.post("/observe", json={"cell": "a", "objects": ARCH}).status_code == 200
        assert anon.get("/cells").status_code == 401
        assert anon.get("/cells/a/categories").status_code == 401
        assert anon.post("/observe", json={"cell": "a", "mode": "recognize", "objects": ARCH}).status_code == 401
        assert ok.get("/cells").status_code == 200
        # Probes stay open; the metrics name the cells, so they are a read like any other.
        assert anon.get("/healthz").status_code == 200
        assert anon.get("/readyz").status_code == 200
        r = anon.get("/metrics")
        assert r.status_code == 401 and r.json()["error"] == "unauthorized", r.text
        assert 'cell="a"' not in r.text
        r = ok.get("/metrics")
        assert r.status_code == 200 and 'artgrid_categories{cell="a"' in r.text, r.text[:500]


def test_metrics_stay_open_without_protect_reads(spawn) -> None:  # type: ignore[no-untyped-def]
    s = spawn(env={"ARTGRID_API_TOKEN": "t0ken"})
    with s.client() as anon:
        assert anon.get("/metrics").status_code == 200


def test_two_authorization_headers_are_refused(spawn) -> None:  # type: ignore[no-untyped-def]
    s = spawn(env={"ARTGRID_API_TOKEN": "t0ken"})
    with s.client() as c:
        for pair in (("Bearer t0ken", "Bearer wrong"), ("Bearer wrong", "Bearer t0ken"), ("Bearer t0ken",) * 2):
            headers = [("authorization", value) for value in pair]
            for method, path in (("POST", "/cells/two"), ("GET", "/cells")):
                r = c.request(method, path, headers=headers)
                assert r.status_code == 401, (pair, method, r.text)
                assert r.json()["error"] == "unauthorized" and "Authorization headers" in r.json()["message"]
        assert c.get("/cells").json() == []  # nothing was created
        assert c.post("/cells/two", headers={"authorization": "Bearer t0ken"}).status_code == 201


def test_no_token_means_open(server) -> None:  # type: ignore[no-untyped-def]
    with server.client() as c:
        assert c.post("/observe", json={"cell": "a", "objects": ARCH}).status_code == 200
        assert c.post("/cells/a/reset").status_code == 200


def test_refuses_public_address_without_token(tmp_path: Path) -> None:
    cmd = [sys.executable, "-m", "client.cli", "serve", "--host", "0.0.0.0", "--port", "1", "--no-zenoh",
           "--data-dir", str(tmp_path / "d")]
    r = subprocess.run(cmd, capture_output=True, text=True, timeout=60, env={"PATH": "/usr/bin:/bin"})
    assert r.returncode == 2
    assert "refusing to listen on non-loopback address 0.0.0.0 without a token" in r.stderr
    assert not (tmp_path / "d").exists()


def test_serve_help_lists_the_flags() -> None:
    r = subprocess.run([sys.executable, "-m", "client.cli", "serve", "--help"], capture_output=True, text=True,
                       timeout=60)
    assert r.returncode == 0
    for flag in ("--host", "--port", "--data-dir", "--zenoh-listen", "--zenoh-connect", "--token-file",
                 "--insecure", "--no-zenoh", "--protect-reads"):
        assert flag in r.stdout


def test_settings_flags_override_environment(monkeypatch, tmp_path: Path) -> None:  # type: ignore[no-untyped-def]
    monkeypatch.setenv("ARTGRID_PORT", "9001")
    monkeypatch.setenv("ARTGRID_HOST", "127.0.0.2")
    monkeypatch.setenv("ARTGRID_ZENOH_LISTEN", '["tcp/127.0.0.1:7450"]')
    monkeypatch.setenv("ARTGRID_CELLS", '["line-*"]')
    s = Settings.from_env_and_args([])
    assert (s.host, s.port, s.zenoh_listen, s.cells) == ("127.0.0.2", 9001, ["tcp/127.0.0.1:7450"], ["line-*"])
    assert s.zenoh_enabled and s.data_dir == Path("artgrid-data") and s.instance_name.endswith(":9001")
    s = Settings.from_env_and_args(
        ["--port", "9100", "--no-zenoh", "--zenoh-connect", "tcp/127.0.0.1:7460", "--zenoh-connect",
         "tcp/127.0.0.1:7461", "--data-dir", str(tmp_path)]
    )
    assert s.port == 9100 and not s.zenoh_enabled and s.data_dir == tmp_path
    assert s.zenoh_connect == ["tcp/127.0.0.1:7460", "tcp/127.0.0.1:7461"] and s.host == "127.0.0.2"


def test_token_file_errors_are_clear(tmp_path: Path) -> None:
    empty = tmp_path / "empty"
    empty.write_text("\n")
    for path, text in ((empty, "is empty"), (tmp_path / "missing", "cannot read token file")):
        try:
            Settings(token_file=path).token()
        except ValueError as exc:
            assert text in str(exc)
        else:
            raise AssertionError("no error for a bad token file")


def test_instance_names_must_be_ascii_tokens() -> None:
    """The name travels in HTTP headers and Zenoh keys: a non-ASCII one is refused at start, not mid-request."""
    from pydantic import ValidationError

    for bad in ("ω-1", "two words", "-lead", "a/b"):
        try:
            Settings(instance_name=bad)
        except ValidationError as exc:
            assert "instance_name" in str(exc)
        else:
            raise AssertionError(f"instance name {bad!r} was accepted")
    assert Settings(instance_name="line1-a.plant:8001").instance_name == "line1-a.plant:8001"
    r = subprocess.run([sys.executable, "-m", "client.cli", "serve", "--instance-name", "ω-1", "--no-zenoh"],
                       capture_output=True, text=True, timeout=120)
    assert r.returncode == 2 and "--instance-name" in r.stderr and len(r.stderr.splitlines()) == 1, r.stderr


def _serve(tmp_path: Path, *args: str, timeout: float = 60) -> subprocess.CompletedProcess[str]:
    cmd = [sys.executable, "-m", "client.cli", "serve", "--port", "1", "--data-dir", str(tmp_path / "d"), *args]
    return subprocess.run(cmd, capture_output=True, text=True, timeout=timeout, env={"PATH": "/usr/bin:/bin"})


def test_zenoh_on_the_network_needs_a_token_too(tmp_path: Path) -> None:
    """A Zenoh write changes memory as much as a REST one: every listener and connection beyond the host counts."""
    from .conftest import free_port

    port = free_port()
    cases = [
        (("--zenoh-listen", f"tcp/0.0.0.0:{port}"), f"listen for Zenoh on non-loopback endpoint tcp/0.0.0.0:{port}"),
        (("--zenoh-listen", f"udp/[::]:{port}"), "listen for Zenoh on non-loopback endpoint udp/[::]"),
        (("--zenoh-listen", "tcp/127.0.0.1:1", "--zenoh-listen", "tcp/robot-host:7447"),
         "listen for Zenoh on non-loopback endpoint tcp/robot-host:7447"),
        (("--zenoh-mode", "client", "--zenoh-connect", "tcp/10.1.2.3:7447"), "connect Zenoh to non-loopback"),
        (("--zenoh-mode", "peer", "--zenoh-connect", "tcp/10.1.2.3:7447"), "connect Zenoh to non-loopback"),
    ]
    for args, text in cases:
        r = _serve(tmp_path, *args)
        lines = r.stderr.strip().splitlines()
        assert r.returncode == 2 and len(lines) == 1, (args, r.stderr)
        assert f"refusing to {text}" in lines[0] and "without a token" in lines[0], (args, r.stderr)
    assert not (tmp_path / "d").exists()
    env = {"ARTGRID_ZENOH_LISTEN": "[]"}
    r = subprocess.run(
        [sys.executable, "-m", "client.cli", "serve", "--port", "1", "--data-dir", str(tmp_path / "d")],
        capture_output=True, text=True, timeout=60, env={"PATH": "/usr/bin:/bin", **env},
    )
    assert r.returncode == 2 and "listen for Zenoh on every interface" in r.stderr, r.stderr
    from service.cli import _network_exposure

    for local in (["tcp/127.0.0.1:7447"], ["udp/[::1]:7447"], ["tcp/localhost:7447"], ["unixsock-stream//tmp/z"]):
        assert _network_exposure(Settings(zenoh_listen=local, zenoh_connect=local)) is None, local
